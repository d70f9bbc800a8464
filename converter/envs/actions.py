"""Action spaces: muscle activations in [0, 1], one per muscle or per exciter group, optionally bilateral.

An action vector ``a`` (length A) drives the model's ``nu`` actuators through a gain matrix
``G`` (nu x A): ``ctrl = clip(G @ clip(a, 0, 1), 0, 1)``. Rows of ``G`` come from ``model.json``:
a muscle drives each of its actuators (fibre segments of a tongue bundle, or the one line actuator of a
jaw muscle) with gain 1; an exciter group drives its actuators with the exciter's gains.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from dm_env import specs

from converter.envs.model_info import ModelInfo
from converter.errors import InputError

CONTROLS = ("muscles", "exciters")

#: Default exciter groups (bilateral): the target muscles of the thesis's protrusion experiment
#: (Tang 2017, §5.2.1). Each entry lists alternatives; the first one the model has is used (the
#: jaw-hyoid model has jaw-side geniohyoid/mylohyoid ``bi_gh``/``bi_my`` instead of the FEM tongue's).
DEFAULT_EXCITERS: tuple[tuple[str, ...], ...] = (
    ("GGP",), ("GGM",), ("GGA",), ("HG",), ("STY",), ("VERTA",), ("VERTM",), ("VERTP",),
    ("TRANSA",), ("TRANSM",), ("TRANSP",), ("GH", "bi_gh"), ("MH", "bi_my"), ("IL",), ("SL",),
    ("bi_ad",), ("bi_pd",), ("bi_sh",), ("bi_at",), ("bi_mt",), ("bi_pt",), ("bi_sm",), ("bi_dm",),
    ("bi_mp",), ("bi_sp",), ("bi_ip",),
)


@dataclass(frozen=True)
class ActionMap:
    """Action names and the (nu, A) gain matrix from actions to actuator controls."""

    names: tuple[str, ...]
    gains: np.ndarray

    @property
    def size(self) -> int:
        return len(self.names)

    def controls(self, action: np.ndarray) -> np.ndarray:
        """Actuator controls (nu,) in [0, 1] for an action (A,); the action is clipped to [0, 1] first."""
        a = np.clip(np.asarray(action, dtype=float).reshape(self.size), 0.0, 1.0)
        return np.clip(self.gains @ a, 0.0, 1.0)

    def spec(self) -> specs.BoundedArray:
        return specs.BoundedArray((self.size,), np.float64, minimum=0.0, maximum=1.0,
                                  name="activations:" + ",".join(self.names))


def _group_gains(info: ModelInfo, name: str) -> dict[int, float]:
    """Actuator id -> gain of an exciter group or a muscle of ``model.json``."""
    idx = info.index
    if name in idx.get("exciters", {}):
        return {info.actuator_id[a]: float(g) for a, g in idx["exciters"][name].items()}
    if name in idx.get("muscles", {}):
        return {a: 1.0 for a in info.muscle_actuators(name)}
    raise InputError(f"'{name}' is neither an exciter group nor a muscle of {info.folder} "
                     f"(exciters: {', '.join(list(idx.get('exciters', {}))[:10])}, ...)")


def _actuator_sides(info: ModelInfo) -> dict[int, str]:
    sides = {}
    for name, m in info.index.get("muscles", {}).items():
        for a in info.muscle_actuators(name):
            sides[a] = str(m.get("side", "mid"))
    return sides


def _name_of(info: ModelInfo, gains: dict[int, float], fallback: str) -> str:
    """A muscle or exciter whose gains equal ``gains`` exactly, else ``fallback``."""
    for name in info.index.get("muscles", {}):
        if set(info.muscle_actuators(name)) == set(gains) and all(g == 1.0 for g in gains.values()):
            return name
    for name in info.index.get("exciters", {}):
        if _group_gains(info, name) == gains:
            return name
    return fallback


def _partner(name: str, muscles: dict) -> str | None:
    """The right-side muscle of a left-side one (``GGP_L`` -> ``GGP_R``, ``lat`` -> ``rat``)."""
    for cand in ((name[:-2] + "_R") if name.endswith("_L") else None, ("r" + name[1:]) if name.startswith("l") else None):
        if cand and cand in muscles and muscles[cand].get("side") == "right":
            return cand
    return None


def _muscle_groups(info: ModelInfo, bilateral: bool) -> list[tuple[str, dict[int, float]]]:
    muscles = info.index.get("muscles", {})
    if not bilateral:
        return [(n, _group_gains(info, n)) for n in muscles]
    out, used = [], set()
    for name, m in muscles.items():
        if name in used:
            continue
        partner = _partner(name, muscles) if m.get("side") == "left" else None
        if partner is None:
            out.append((name, _group_gains(info, name)))
            used.add(name)
            continue
        gains = {**_group_gains(info, name), **_group_gains(info, partner)}
        base = name[:-2] if name.endswith("_L") else name[1:]
        out.append((_name_of(info, gains, base), gains))
        used.update((name, partner))
    return out


def _split_sides(info: ModelInfo, name: str, gains: dict[int, float]) -> list[tuple[str, dict[int, float]]]:
    """A group's left and right halves (each named by the matching muscle/exciter where one exists)."""
    sides = _actuator_sides(info)
    halves = {s: {a: g for a, g in gains.items() if sides.get(a, "mid") == s} for s in ("left", "right", "mid")}
    if not halves["left"] or not halves["right"]:
        return [(name, gains)]
    out = [(_name_of(info, halves[s], f"{name}_{s[0].upper()}"), halves[s]) for s in ("left", "right")]
    if halves["mid"]:
        out.append((f"{name}_M", halves["mid"]))
    return out


def build_action_map(info: ModelInfo, controls: str = "muscles", bilateral: bool = False,
                     groups: list[str] | tuple[str, ...] | None = None) -> ActionMap:
    """The action space of a model.

    * ``controls="muscles"``: one action per ``model.json`` muscle (with ``bilateral``, one per left/right
      pair, named by the bilateral exciter where one exists, e.g. ``bi_at``, ``GGP``).
    * ``controls="exciters"``: one action per exciter group of ``groups`` (exciter or muscle names;
      default :data:`DEFAULT_EXCITERS`). Without ``bilateral`` each bilateral group is split into its
      left and right halves (e.g. ``GGP`` -> ``GGP_L``, ``GGP_R``; ``bi_ad`` -> ``lad``, ``rad``).
    """
    if controls not in CONTROLS:
        raise InputError(f"controls must be one of {', '.join(CONTROLS)}, not {controls!r}")
    if controls == "muscles":
        if groups is not None:
            raise InputError("groups= applies to controls='exciters' only")
        pairs = _muscle_groups(info, bilateral)
    else:
        if groups is None:
            have = set(info.index.get("exciters", {})) | set(info.index.get("muscles", {}))
            groups = [next(n for n in alts if n in have) for alts in DEFAULT_EXCITERS if any(n in have for n in alts)]
        pairs = []
        for g in groups:
            gains = _group_gains(info, g)
            pairs += [(g, gains)] if bilateral else _split_sides(info, g, gains)
    if not pairs:
        raise InputError(f"{info.folder}: the model has no muscles to control")
    names = [n for n, _ in pairs]
    if len(set(names)) != len(names):
        raise InputError(f"duplicate action names in {names}")
    gains = np.zeros((info.model.nu, len(pairs)))
    for j, (_, g) in enumerate(pairs):
        for a, v in g.items():
            gains[a, j] = v
    return ActionMap(tuple(names), gains)
