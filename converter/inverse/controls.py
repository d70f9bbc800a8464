"""QP controls: individual muscles or exciter groups of a model, with a bilateral option.

A control is a name from ``model.json``: an exciter group (``GGP`` = GGP_L + GGP_R, ``bi_ad`` =
lad + rad, ``VERT`` = VERTA/M/P of both sides, ...) or a muscle (``GGP_L``, ``lad``). Each control
drives its actuators with the group's gains: ``ctrl = clip(E a, 0, 1)`` with ``E`` (nu, nc). Controls
must not share actuators (otherwise the clamp at 1 would make the map nonlinear and the reported
activations ambiguous).

``bilateral=True`` turns every unilateral muscle name into its left+right pair (thesis §5.2.1: "we
enforce the left and right muscles to be activated together and with the same intensity"): the
pair is the model's exciter group when one covers exactly the two muscles (``bi_ad``, ``GGP``),
else a synthetic group named after the left muscle's stem.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from converter.errors import InputError


@dataclass
class ControlMap:
    """Controls -> actuator controls. ``E`` is (nu, nc); ``members[j]`` lists the muscles of control j."""

    names: list[str]
    E: np.ndarray
    members: list[list[str]]
    absent: list[str]

    @property
    def n(self) -> int:
        return len(self.names)

    def ctrl(self, a: np.ndarray) -> np.ndarray:
        """Actuator controls (nu,) for activations ``a`` (nc,)."""
        return np.clip(self.E @ np.asarray(a, float), 0.0, 1.0)

    def activations_from_ctrl(self, ctrl: np.ndarray) -> np.ndarray:
        """Least-squares activations that reproduce ``ctrl`` (for comparing a forward program)."""
        a, *_ = np.linalg.lstsq(self.E, np.asarray(ctrl, float), rcond=None)
        return a


def _muscle_actuators(index: dict, muscle: str) -> dict[str, float]:
    return {a: 1.0 for a in index["muscles"][muscle]["actuators"]}


def _group_muscles(index: dict, gains: dict[str, float]) -> list[str]:
    acts = set(gains)
    return [m for m, info in index["muscles"].items() if acts & set(info["actuators"])]


def _pair(index: dict, muscle: str) -> tuple[str, list[str]] | None:
    """(name, [left, right]) of a unilateral muscle's bilateral pair, or None (midline muscle)."""
    info = index["muscles"][muscle]
    side = info.get("side")
    if side not in ("left", "right"):
        return None
    if muscle.endswith(("_L", "_R")):
        stem, partner = muscle[:-2], muscle[:-2] + ("_R" if muscle.endswith("_L") else "_L")
    elif muscle[:1] in ("l", "r"):
        stem, partner = muscle[1:], ("r" if muscle[0] == "l" else "l") + muscle[1:]
    else:
        return None
    if partner not in index["muscles"]:
        return None
    pair = sorted([muscle, partner], key=lambda m: index["muscles"][m].get("side") != "left")
    acts = set(index["muscles"][pair[0]]["actuators"]) | set(index["muscles"][pair[1]]["actuators"])
    for cand in (f"bi_{stem}", stem):
        if cand in index.get("exciters", {}) and set(index["exciters"][cand]) == acts:
            return cand, pair
    return stem, pair


def resolve_control(index: dict, name: str, bilateral: bool) -> tuple[str, dict[str, float], list[str]] | None:
    """(control name, {actuator: gain}, member muscles) of one control name, or None if unknown."""
    if name in index.get("exciters", {}):
        gains = dict(index["exciters"][name])
        return name, gains, _group_muscles(index, gains)
    if name in index.get("muscles", {}):
        if bilateral:
            pair = _pair(index, name)
            if pair is not None:
                cname, muscles = pair
                gains = {}
                for m in muscles:
                    gains.update(_muscle_actuators(index, m))
                return cname, gains, muscles
        return name, _muscle_actuators(index, name), [name]
    return None


def default_control_names(index: dict, bilateral: bool) -> list[str]:
    """Every muscle of the model once (pairs merged when ``bilateral``), in model.json order."""
    out, seen = [], set()
    for m in index.get("muscles", {}):
        name = m
        if bilateral:
            pair = _pair(index, m)
            if pair is not None:
                name = pair[0]
        if name not in seen:
            seen.add(name)
            out.append(name)
    return out


def build_control_map(index: dict, actuator_id: dict[str, int], nu: int, names: list[str] | None,
                      *, bilateral: bool = False, absent: tuple[str, ...] = ()) -> ControlMap:
    """Resolve control names against a model's ``model.json``.

    ``names=None`` uses every muscle (:func:`default_control_names`). Names listed in ``absent`` that
    the model lacks are dropped and reported; any other unknown name raises :class:`InputError`.
    """
    names = default_control_names(index, bilateral) if names is None else list(names)
    if not names:
        raise InputError("no controls: list at least one muscle or exciter group")
    cols, out_names, members, dropped = [], [], [], []
    owner: dict[int, str] = {}
    for name in names:
        res = resolve_control(index, name, bilateral)
        if res is None:
            if name in absent:
                dropped.append(name)
                continue
            raise InputError(f"control '{name}' is neither an exciter group nor a muscle of this model "
                             f"(declare it in absent = [...] if the model lacks it)")
        cname, gains, muscles = res
        if cname in out_names:
            continue  # e.g. both 'lad' and 'rad' listed with bilateral = true
        col = np.zeros(nu)
        for act, g in gains.items():
            i = actuator_id[act]
            if i in owner:
                raise InputError(f"controls '{owner[i]}' and '{cname}' share actuator '{act}': "
                                 f"controls must drive disjoint actuators")
            owner[i] = cname
            col[i] += g
        cols.append(col)
        out_names.append(cname)
        members.append(muscles)
    return ControlMap(out_names, np.column_stack(cols), members, dropped)
