"""Volumetric locking of linear-tet splits in MuJoCo 4.0.1 flex, and the FRANK split statistics.

Measures the static tip deflection of a clamped cantilever (80×20×20 mm, h = 5 mm, 16×4×4 hexes)
under a small uniform body load, as a fraction of the Timoshenko beam solution, for

* ``split_to_tets`` (what the writer uses; all 5-tet on a structured grid),
* the Kuhn 6-tet split (all 6 tets around the main diagonal),
* the "lowest global index" 6-tet split (each quad face cut through its smallest node id, the rule
  of the oracle tongue split),

with Stable Neo-Hookean elasticity (``elastic3d=1``), ``integrator="discrete"``, explicit flex,
settled by mass-proportional damping, at ν = 0.45 and 0.49. It then prints the
``split_to_tets`` statistics of the tongue (rest posture) and the face.

Run::

    FRANKMJ_ARTISYNTH_DIR=/work/shared/artisynth_models /work/venv/bin/python benchmarks/locking.py

Units: SI (m, Pa, kg, s); deflections printed in mm.
"""

from __future__ import annotations

import argparse
import itertools
import time
import warnings
from dataclasses import dataclass

import numpy as np

from converter.mjcf.tetsplit import TetSplit, split_to_tets, template, tet_volumes

L, B, H, STEP = 0.080, 0.020, 0.020, 0.005
YOUNG, DENSITY = 6000.0, 1040.0
GRAVITY = 0.12  # m/s²: Euler-Bernoulli tip deflection ≈ 3.2 mm = 4 % of L at E = 6 kPa


def hex_grid(nx: int, ny: int, nz: int, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Nodes ``(N, 3)`` (m) and hexes ``(nx·ny·nz, 8)`` (ANSYS order) of a structured grid."""
    idx = np.arange((nx + 1) * (ny + 1) * (nz + 1)).reshape(nx + 1, ny + 1, nz + 1)
    grid = np.meshgrid(np.arange(nx + 1), np.arange(ny + 1), np.arange(nz + 1), indexing="ij")
    nodes = np.stack(grid, axis=-1).reshape(-1, 3) * h
    i, j, k = (a.ravel() for a in np.meshgrid(np.arange(nx), np.arange(ny), np.arange(nz), indexing="ij"))
    corners = [(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0), (0, 0, 1), (1, 0, 1), (1, 1, 1), (0, 1, 1)]
    hexes = np.stack([idx[i + a, j + b, k + c] for a, b, c in corners], axis=1)
    return nodes.astype(float), hexes


def kuhn_split(hexes: np.ndarray) -> np.ndarray:
    """Kuhn / Freudenthal 6-tet split (conforming on a structured, equally oriented grid)."""
    pos = {(0, 0, 0): 0, (1, 0, 0): 1, (1, 1, 0): 2, (0, 1, 0): 3, (0, 0, 1): 4, (1, 0, 1): 5, (1, 1, 1): 6, (0, 1, 1): 7}
    local = []
    for perm in itertools.permutations(range(3)):
        p = np.zeros(3, dtype=int)
        path = [pos[tuple(p)]]
        for axis in perm:
            p[axis] = 1
            path.append(pos[tuple(p)])
        local.append(path)
    ref = np.array(list(pos), dtype=float)[np.argsort(list(pos.values()))]
    t = np.array(local)
    sign = tet_volumes(ref, t) > 0
    t = np.where(sign[:, None], t, t[:, [0, 2, 1, 3]])
    return hexes[:, t].reshape(-1, 4)


def min_index_split(nodes: np.ndarray, hexes: np.ndarray) -> np.ndarray:
    """6-tet split with every quad face cut through its smallest node index (the oracle's rule).

    Per hex, the best-quality 6-tet triangulation with exactly those diagonals is taken.
    """
    tpl = template("hex")
    g = hexes[:, tpl.quads]  # (n, 6, 4)
    want_local = np.argmin(g, axis=2) % 2  # local diagonal through the min node
    out = []
    for e in range(len(hexes)):
        match = np.nonzero((tpl.diag == want_local[e]).all(axis=1) & (tpl.ntet == 6))[0]
        best, best_q = None, -1.0
        for k in match:
            t = hexes[e][tpl.tets_of(int(k))]
            v = tet_volumes(nodes, t)
            q = float(v.min())
            if q > best_q:
                best, best_q = t, q
        if best is None:
            raise RuntimeError(f"hex {e}: no triangulation with min-index diagonals")
        out.append(best)
    return np.concatenate(out)


def timoshenko_tip(young: float, poisson: float, q: float) -> float:
    """Tip deflection (m) of a clamped rectangular cantilever under uniform load ``q`` (N/m)."""
    i2 = B * H**3 / 12.0
    g = young / (2 * (1 + poisson))
    kappa = 10 * (1 + poisson) / (12 + 11 * poisson)
    return q * L**4 / (8 * young * i2) + q * L**2 / (2 * kappa * g * B * H)


@dataclass
class Result:
    """Static tip deflection (m) and the last-0.5 s change (m) of one run."""

    tip: float
    drift: float
    wall: float
    n_tets: int


def cantilever(tets: np.ndarray, nodes: np.ndarray, poisson: float, t_end: float = 6.0, dt: float = 0.01,
               alpha: float = 15.0) -> Result:
    """Settle the cantilever (clamped at x = 0) and return the mean tip deflection."""
    import mujoco

    vol = tet_volumes(nodes, tets)
    assert vol.min() > 0
    mass = np.zeros(len(nodes))
    np.add.at(mass, tets.ravel(), np.repeat(vol * DENSITY / 4.0, 4))
    clamped = nodes[:, 0] < 1e-9
    spec = mujoco.MjSpec()
    spec.compiler.degree = False
    spec.option.timestep = dt
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_DISCRETE
    spec.option.solver = mujoco.mjtSolver.mjSOL_NEWTON
    spec.option.gravity = [0.0, 0.0, -GRAVITY]
    bodies, vert = [], []
    for i, p in enumerate(nodes):
        if clamped[i]:
            bodies.append("world")
            vert += list(p)
            continue
        b = spec.worldbody.add_body(name=f"v{i}", pos=p, explicitinertial=True, ipos=[0, 0, 0],
                                    mass=mass[i], inertia=[mass[i] * 4e-6] * 3)
        for ax in np.eye(3):
            b.add_joint(type=mujoco.mjtJoint.mjJNT_SLIDE, axis=ax)
        bodies.append(f"v{i}")
        vert += [0.0, 0.0, 0.0]
    fl = spec.add_flex(name="beam", dim=3, radius=5e-4, vertbody=bodies, vert=vert,
                       elem=tets.ravel().tolist(), young=YOUNG, poisson=poisson, damping=0.0,
                       contype=0, conaffinity=0)
    fl.elastic3d = 1
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        m = spec.compile()
    d = mujoco.MjData(m)
    tip_nodes = np.nonzero(nodes[:, 0] > L - 1e-9)[0]
    tip_dofs = np.array([m.joint(m.body(f"v{i}").jntadr[0] + 2).dofadr[0] for i in tip_nodes])
    m0 = m.dof_M0.copy()
    n = int(round(t_end / dt))
    hist = []
    t0 = time.perf_counter()
    for _ in range(n):
        d.qfrc_applied[:] = -alpha * m0 * d.qvel  # mass-proportional settling damping
        mujoco.mj_step(m, d)
        hist.append(-float(d.qpos[tip_dofs].mean()))
    wall = time.perf_counter() - t0
    k = int(round(0.5 / dt))
    return Result(tip=hist[-1], drift=abs(hist[-1] - hist[-1 - k]), wall=wall, n_tets=len(tets))


def split_report(name: str, split: TetSplit, seconds: float) -> str:
    s = split.summary()
    return (f"{name}: {s['n_elements']} elements -> {s['n_tets']} tets in {seconds:.2f} s; methods {s['methods']}; "
            f"non-positive {s['n_nonpositive']}; min tet eta {s['min_eta']:.4f}; eta<0.05: {s['n_eta_lt_0_05']}; "
            f"Steiner points {s['n_added_nodes']}; reoriented {s['n_reoriented']}; "
            f"frustrated hex-hex faces (preferred 5-tet colouring) {s['preferred_5tet_violations']}")


def frank_statistics() -> list[str]:
    """``split_to_tets`` statistics of the tongue (rest posture) and the face."""
    from converter.data import fetch
    from converter.io.ansys import read_ansys_mesh

    lines = []
    tongue = read_ansys_mesh(fetch("tongue3d/geometry/tongue.node"), fetch("tongue3d/geometry/tongue.elem"))
    rest = np.loadtxt(fetch("jawTongue/geometry/tongue_rest_il01.txt"))[: tongue.n_nodes()] / 1000.0
    for label, x in (("tongue (rest posture)", rest), ("tongue (tongue.node)", tongue.nodes)):
        t0 = time.perf_counter()
        sp = split_to_tets(x, tongue.cells)
        lines.append(split_report(label, sp, time.perf_counter() - t0))
        if "rest" in label:
            lines.append(f"  6-tet hexes (0-based): {np.nonzero(sp.method == 'hex6')[0].tolist()}")
    face = read_ansys_mesh(fetch("face/geometry/badinface_oop_csa_midsagittal.node"),
                           fetch("face/geometry/badinface_oop_csa_midsagittal.elem"))
    t0 = time.perf_counter()
    sp = split_to_tets(face.nodes, face.cells)
    lines.append(split_report("face", sp, time.perf_counter() - t0))
    return lines


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--poisson", type=float, nargs="+", default=[0.45, 0.49])
    ap.add_argument("--t-end", type=float, default=6.0, help="settling time (s)")
    ap.add_argument("--no-frank", action="store_true", help="skip the tongue/face statistics")
    args = ap.parse_args()

    nodes, hexes = hex_grid(int(round(L / STEP)), int(round(B / STEP)), int(round(H / STEP)), STEP)
    t0 = time.perf_counter()
    sp = split_to_tets(nodes, {"hex": hexes})
    t_split = time.perf_counter() - t0
    splits = {
        f"split_to_tets ({sp.count('hex5')}x5 + {sp.count('hex6')}x6)": sp.tets,
        "Kuhn 6-tet": kuhn_split(hexes),
        "min-index 6-tet (oracle rule)": min_index_split(nodes, hexes),
    }
    print(f"cantilever {L * 1e3:.0f}x{B * 1e3:.0f}x{H * 1e3:.0f} mm, h {STEP * 1e3:.0f} mm, {len(hexes)} hexes, "
          f"{len(nodes)} nodes; E {YOUNG:g} Pa, rho {DENSITY:g}, g {GRAVITY} m/s^2; SNH, discrete, dt 10 ms, "
          f"settle {args.t_end:g} s (split_to_tets: {t_split * 1e3:.0f} ms)")
    q = DENSITY * GRAVITY * B * H
    header = f"{'split':36s} {'tets':>5s} " + " ".join(f"{'nu=' + str(nu):>22s}" for nu in args.poisson)
    print(header)
    for name, tets in splits.items():
        cells = []
        for nu in args.poisson:
            r = cantilever(tets, nodes, nu, t_end=args.t_end)
            ref = timoshenko_tip(YOUNG, nu, q)
            cells.append(f"{r.tip * 1e3:6.3f} mm = {r.tip / ref:5.3f} (d{r.drift * 1e3:.0e})")
        print(f"{name:36s} {len(tets):5d} " + " ".join(f"{c:>22s}" for c in cells))
    print("Timoshenko tip deflection: " + ", ".join(
        f"nu={nu}: {timoshenko_tip(YOUNG, nu, q) * 1e3:.3f} mm" for nu in args.poisson))
    if not args.no_frank:
        for line in frank_statistics():
            print(line)


if __name__ == "__main__":
    main()
