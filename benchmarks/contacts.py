"""Tongue-bone contact: cost and effect of :mod:`converter.mjcf.contacts` on the jaw-hyoid-tongue model.

Usage::

    FRANKMJ_ARTISYNTH_DIR=../shared/artisynth_models python benchmarks/contacts.py [--scenarios vowel_i vowel_a]
        [--variants off on] [--end 0.4]

For each variant (contacts off / on) and scenario it builds the model in memory (the writer's
``build_spec`` plus :func:`add_tongue_contacts` when the writer does not add them itself), runs the
scenario from rest and prints:

* ms per step: median over the settling phase (gravity only) and over the activation phase;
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


def run(template, m, index: dict, scenario_path: Path, end: float | None) -> dict:
    from converter.sim.forward import ModelHandle, inverted_tets
    from converter.sim.scenario import compile_program, load_scenario

    h = ModelHandle(m, index)
    sc = load_scenario(scenario_path)
    program = compile_program(sc, h.index, h.actuator_id, m.nu)
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    n_steps = int(round((end or sc.protocol.end) / m.opt.timestep))
    t_settle, t_act, ncon = [], [], []
    ok = True
    for _ in range(n_steps):
        d.ctrl[:] = program.controls(d.time + m.opt.timestep)
        t0 = time.perf_counter()
        mujoco.mj_step(m, d)
        (t_settle if d.time <= sc.protocol.settle + 1e-9 else t_act).append(time.perf_counter() - t0)
        ncon.append(d.ncon)
        if not np.isfinite(d.qpos).all():
            ok = False
            break
    info = index["flexes"]["tongue"]
    free = np.array([i for i, b in enumerate(info["vertex_bodies"]) if b.startswith("tongue_v")])
    res = {"stable": ok, "t_end": float(d.time),
           "ms_settle": float(np.median(t_settle) * 1e3) if t_settle else float("nan"),
           "ms_active": float(np.median(t_act) * 1e3) if t_act else float("nan"),
           "mean_contacts": float(np.mean(ncon)), "max_contacts": int(np.max(ncon))}
    if not ok:
        return res
    res["inverted_tets"] = inverted_tets(m, d.flexvert_xpos)
    res["warnings"] = {mujoco.mjtWarning(i).name: int(d.warning[i].number)
                       for i in range(int(mujoco.mjtWarning.mjNWARNING)) if d.warning[i].number}
    pen = penetration(template, m, d, free)
    res.update({f"penetration_{k}_mm" if not k.endswith("mm") else k: (v * 1e3 if isinstance(v, float) else v)
                for k, v in pen.items()})
    x_front = float(d.flexvert_xpos[free, 0].min())
    for marker in ("upperincisor", "lowerincisor"):
        site = index["markers"].get(marker)
        if site:
            sid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, site)
            res[f"behind_{marker}_mm"] = (x_front - float(d.site_xpos[sid, 0])) * 1e3
    return res


def main(argv: list[str] | None = None) -> int:
    from converter.template import build_template

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenarios", nargs="+", default=["vowel_i", "vowel_a"])
    ap.add_argument("--variants", nargs="+", default=["off", "on"], choices=["off", "on"])
    ap.add_argument("--end", type=float, default=None, help="stop at this time (s) instead of the scenario end")
    args = ap.parse_args(argv)
    template = build_template("jaw_hyoid_tongue")
    assets = Path(tempfile.mkdtemp(prefix="frankmj-contacts-"))
    for variant in args.variants:
        t0 = time.perf_counter()
        m, index = build_model(template, variant == "on", assets=assets)
        t_build = time.perf_counter() - t0
        n_patch = sum(1 for i in range(m.ngeom)
                      if (mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, i) or "").count("_contact"))
        print(f"contacts {variant}: {n_patch} patch geoms, ngeom {m.ngeom}, nv {m.nv}, build+compile {t_build:.1f} s")
        for note in index["notes"]:
            if note.startswith("contacts:"):
                print("  " + note)
        for name in args.scenarios:
            r = run(template, m, index, ROOT / "scenarios" / f"{name}.toml", args.end)
            keys = ", ".join(f"{k}={v:.2f}" if isinstance(v, float) else f"{k}={v}" for k, v in r.items())
            print(f"  {name}: {keys}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
