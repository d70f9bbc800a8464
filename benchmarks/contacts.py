"""Tongue-bone contact: cost and effect of :mod:`converter.mjcf.contacts` on the jaw-hyoid-tongue model.

Usage::

    FRANKMJ_ARTISYNTH_DIR=../shared/artisynth_models python benchmarks/contacts.py [--scenarios vowel_i vowel_a]
        [--variants off on] [--end 0.4]

For each variant (contacts off / on) and scenario it builds the model in memory (the writer's
``build_spec`` plus :func:`add_tongue_contacts` when the writer does not add them itself), runs the
scenario from rest and prints:

* ms per step: median over the settling phase (gravity only) and over the activation phase, the
  minimum over the activation phase, and the median time of the collision stage (MuJoCo timer); the
  variants are stepped alternately, so a loaded machine slows them alike;
* stability: finite state, inverted tets (sign change against the rest configuration), warnings;
* penetration at the end: the deepest free tongue vertex behind the oral side of the maxilla and of
  the jaw (exact point-triangle distances to the original meshes, signed by the closest face's
  normal, which points into the mouth; vertices within 6 mm of the surface are considered);
* whether the tongue stays behind the incisors: the most anterior (smallest x) tongue vertex
  against the upper and lower incisor tip markers (positive = behind them, in mm);
* contacts: mean active contacts per step and the geom counts.
"""

from __future__ import annotations

import argparse
import dataclasses
import tempfile
import time
from pathlib import Path

import mujoco
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
PENETRATION_BAND = 0.006  # m: only vertices this close to a bone surface count for its penetration


def build_model(template, contacts: bool, contact_opts=None, assets: Path | None = None):
    """Compile the jaw-hyoid-tongue model with or without tongue contacts; returns (model, index dict)."""
    from converter.mjcf import writer
    from converter.mjcf.contacts import add_tongue_contacts
    from converter.mjcf.export import _write_obj

    has_field = "contacts" in {f.name for f in dataclasses.fields(writer.WriterOptions)}
    opts = writer.WriterOptions(contacts=contacts) if has_field else writer.WriterOptions()
    spec, index = writer.build_spec(template, opts)
    if contacts and not has_field:
        add_tongue_contacts(spec, template, index.notes, opts=contact_opts)
    assets = assets or Path(tempfile.mkdtemp(prefix="frankmj-contacts-"))
    for part in template.rigid.values():
        if not (assets / f"{part.name}.obj").exists():
            _write_obj(assets / f"{part.name}.obj", part.mesh.vertices, part.mesh.faces)
    spec.meshdir = str(assets)
    return spec.compile(), index.to_dict()


def signed_distance(points: np.ndarray, vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distance (m) of points to a mesh and its sign by the closest face's normal (+ = oral side)."""
    from converter.geometry import closest_points_on_mesh

    q, d, f = closest_points_on_mesh(points, vertices, faces)
    a, b, c = (vertices[faces[f, i]] for i in range(3))
    n = np.cross(b - a, c - a)
    n /= np.linalg.norm(n, axis=1)[:, None]
    s = np.sign(((points - q) * n).sum(axis=1))
    return d, s


def penetration(template, m, d, free: np.ndarray) -> dict[str, float]:
    """Deepest penetration (m, >= 0) of the free tongue vertices into the maxilla and jaw at state ``d``."""
    out = {}
    p = d.flexvert_xpos[free]
    for bone in ("maxilla", "jaw"):
        mesh = template.rigid[bone].mesh
        b = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, bone)
        if template.rigid[bone].fixed or b < 0:
            T = template.rigid[bone].pose
            V = mesh.vertices @ T[:3, :3].T + T[:3, 3]
        else:
            V = mesh.vertices @ d.xmat[b].reshape(3, 3).T + d.xpos[b]
        lo, hi = V.min(0) - PENETRATION_BAND, V.max(0) + PENETRATION_BAND
        near = np.all((p > lo) & (p < hi), axis=1)
        dist, sign = signed_distance(p[near], V, mesh.faces) if near.any() else (np.zeros(0), np.zeros(0))
        inside = (sign < 0) & (dist < PENETRATION_BAND)
        out[bone] = float(dist[inside].max()) if inside.any() else 0.0
        out[f"{bone}_n_over_0.5mm"] = int((dist[inside] > 5e-4).sum())
    return out


def run_lockstep(template, models: dict[str, tuple], scenario_path: Path, end: float | None) -> dict[str, dict]:
    """Run one scenario on several models, stepping them alternately so machine load hits all alike."""
    from converter.sim.forward import ModelHandle, inverted_tets
    from converter.sim.scenario import compile_program, load_scenario

    sc = load_scenario(scenario_path)
    runs = {}
    for key, (m, index) in models.items():
        h = ModelHandle(m, index)
        d = mujoco.MjData(m)
        mujoco.mj_forward(m, d)
        runs[key] = {"m": m, "d": d, "index": index, "ok": True, "settle": [], "active": [], "coll": [], "ncon": [],
                     "program": compile_program(sc, h.index, h.actuator_id, m.nu)}
    dt = next(iter(models.values()))[0].opt.timestep
    for _ in range(int(round((end or sc.protocol.end) / dt))):
        for r in runs.values():
            if not r["ok"]:
                continue
            m, d = r["m"], r["d"]
            d.ctrl[:] = r["program"].controls(d.time + m.opt.timestep)
            c0 = d.timer[mujoco.mjtTimer.mjTIMER_POS_COLLISION].duration  # cumulative, s
            t0 = time.perf_counter()
            mujoco.mj_step(m, d)
            r["settle" if d.time <= sc.protocol.settle + 1e-9 else "active"].append(time.perf_counter() - t0)
            r["coll"].append(d.timer[mujoco.mjtTimer.mjTIMER_POS_COLLISION].duration - c0)
            r["ncon"].append(d.ncon)
            r["ok"] = bool(np.isfinite(d.qpos).all())
    out = {}
    for key, r in runs.items():
        m, d, index = r["m"], r["d"], r["index"]
        res = {"stable": r["ok"], "t_end": float(d.time),
               "ms_settle": float(np.median(r["settle"]) * 1e3) if r["settle"] else float("nan"),
               "ms_active": float(np.median(r["active"]) * 1e3) if r["active"] else float("nan"),
               "ms_active_min": float(np.min(r["active"]) * 1e3) if r["active"] else float("nan"),
               "ms_collision": float(np.median(r["coll"]) * 1e3),
               "mean_contacts": float(np.mean(r["ncon"])), "max_contacts": int(np.max(r["ncon"]))}
        out[key] = res
        if not r["ok"]:
            continue
        res["inverted_tets"] = inverted_tets(m, d.flexvert_xpos)
        res["warnings"] = {mujoco.mjtWarning(i).name: int(d.warning[i].number)
                           for i in range(int(mujoco.mjtWarning.mjNWARNING)) if d.warning[i].number}
        info = index["flexes"]["tongue"]
        free = np.array([i for i, b in enumerate(info["vertex_bodies"]) if b.startswith("tongue_v")])
        pen = penetration(template, m, d, free)
        for bone in ("maxilla", "jaw"):
            res[f"penetration_{bone}_mm"] = pen[bone] * 1e3
            res[f"n_{bone}_over_0.5mm"] = pen[f"{bone}_n_over_0.5mm"]
        x_front = float(d.flexvert_xpos[free, 0].min())
        for marker in ("upperincisor", "lowerincisor"):
            site = index["markers"].get(marker)
            if site:
                sid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, site)
                res[f"behind_{marker}_mm"] = (x_front - float(d.site_xpos[sid, 0])) * 1e3
    return out


def _fmt(v) -> str:
    return f"{v:.2f}" if isinstance(v, float) else str(v)


def main(argv: list[str] | None = None) -> int:
    from converter.template import build_template

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenarios", nargs="+", default=["vowel_i", "vowel_a"])
    ap.add_argument("--variants", nargs="+", default=["off", "on"], choices=["off", "on"])
    ap.add_argument("--end", type=float, default=None, help="stop at this time (s) instead of the scenario end")
    args = ap.parse_args(argv)
    template = build_template("jaw_hyoid_tongue")
    assets = Path(tempfile.mkdtemp(prefix="frankmj-contacts-"))
    models = {}
    for variant in args.variants:
        t0 = time.perf_counter()
        m, index = build_model(template, variant == "on", assets=assets)
        n_patch = sum(1 for i in range(m.ngeom) if "_contact" in (mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, i) or ""))
        print(f"contacts {variant}: {n_patch} patch geoms, ngeom {m.ngeom}, nv {m.nv}, "
              f"build+compile {time.perf_counter() - t0:.1f} s")
        for note in index["notes"]:
            if note.startswith("contacts:"):
                print("  " + note)
        models[variant] = (m, index)
    for name in args.scenarios:
        print(f"{name} (models stepped alternately; ms are medians of single-thread mj_step wall time):")
        for variant, r in run_lockstep(template, models, ROOT / "scenarios" / f"{name}.toml", args.end).items():
            print(f"  contacts {variant}: " + ", ".join(f"{k}={_fmt(v)}" for k, v in r.items()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
