"""Forward-simulation speed: ms per step, real-time factor (one thread), accuracy, memory.

Usage::

    FRANKMJ_ARTISYNTH_DIR=../shared/artisynth_models python benchmarks/forward.py [--templates jaw_hyoid_tongue jaw_hyoid_tongue_larynx frank]
        [--steps 80] [--timestep 0.005] [--dof-orders amd file] [--python OTHER_PYTHON ...] [--rounds 2]

Every row runs in its own process (so the memory figure is that row's): it builds the template,
exports a model folder (``--dof-orders``: the writer's vertex-body order, see
``converter.mjcf.dof_order``), then runs the vowel /a/ program (scenarios/vowel_a.toml) for
``--steps`` steps and prints the median step time, the real-time factor, MuJoCo's stage timers
(position, velocity, constraint, smooth solve), the largest Newton iteration count and the steps that
ran out of arena (``mjWARN_CNSTRFULL``), the end-posture node error against a dt 2 ms run of the same
model over the same time, the export time and the peak memory. ``--python`` adds the same rows
under other interpreters (for example a venv with MuJoCo 4.0.1, where only ``--dof-orders file``
matches what frankmj exported then); rows of one template run interleaved, ``--rounds`` times, and
the best median is printed, because this machine's speed drifts over minutes.

Each row also prints a **floor**: MuJoCo's position and velocity stages (kinematics, collisions,
flex stiffness assembly, passive forces) plus one CHOLMOD factorisation (its AMD ordering, the
symbolic analysis reused) of the step's effective metric M + hD + h^2 K + J'DJ: what no implicit
step of this mesh can go below, since it must assemble the stiffness and factorise the metric once.
``step/floor`` says how far MuJoCo's step is from it.

``--sweep`` instead runs /a/ on jaw_hyoid_tongue at several timesteps, with and without the
constraint stage (TMJ guide equality, joint limits, tongue-bone contacts), and with MuJoCo's default
solver iteration cap (100) beside the exported models' cap (``converter.mjcf.writer.NEWTON_ITERATIONS``),
and prints the cost, the real-time factor, the share of MuJoCo's constraint stage and the end-posture
node error against a dt = 2 ms reference run: the accuracy each speed setting costs. The rows run
interleaved, three rounds, best median (the machine's speed drifts over minutes).
"""

from __future__ import annotations

import argparse
import copy
import json
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def run_one(template: str, steps: int, timestep: float, dof_order: str = "amd") -> dict:
    import mujoco

    from converter.mjcf.export import load_index, load_model, write_model_folder
    from converter.sim.forward import ModelHandle
    from converter.template import build_template

    t0 = time.perf_counter()
    tpl = build_template(template)
    t_build = time.perf_counter() - t0
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        opts = _writer_options(timestep, dof_order)
        folder = write_model_folder(tpl, Path(tmp) / "m", opts)
        t_export = time.perf_counter() - t0
        h = ModelHandle(load_model(folder), load_index(folder))
    m = h.model
    prog = _vowel_a(h)
    times, d, _, _, stats = _run_program(m, prog, steps)
    ref_model = copy.copy(m)
    ref_model.opt.timestep = 0.002
    _, ref, _, _, _ = _run_program(ref_model, prog, round(steps * timestep / 0.002))
    err = np.linalg.norm(d.flexvert_xpos - ref.flexvert_xpos, axis=1) * 1e3 if m.nflexvert else np.zeros(1)
    return {
        "template": template, "mujoco": mujoco.__version__, "dof_order": dof_order,
        "nq": m.nq, "nv": m.nv, "nu": m.nu, "nflexvert": m.nflexvert,
        "timestep_s": m.opt.timestep, "steps": steps,
        "ms_per_step_median": float(np.median(times) * 1e3), "ms_per_step_p90": float(np.percentile(times, 90) * 1e3),
        "realtime_factor": float(m.opt.timestep / np.median(times)),
        "template_build_s": t_build, "export_s": t_export,
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
        "finite": bool(np.isfinite(d.qpos).all()),
        "node_error_mm_mean": float(err.mean()), "node_error_mm_max": float(err.max()),
        "floor_ms": _floor_ms(m, d), **stats,
    }


def _writer_options(timestep: float, dof_order: str):  # type: ignore[no-untyped-def]
    """Writer options of a row; older frankmj writers (no ``dof_order``) export in file order."""
    from converter.mjcf.writer import WriterOptions

    try:
        return WriterOptions(timestep=timestep, dof_order=dof_order)
    except TypeError:
        if dof_order != "file":
            raise SystemExit(f"this frankmj writer has no dof order {dof_order!r} (it writes node-file order)") from None
        return WriterOptions(timestep=timestep)


def _floor_ms(m, d) -> float:  # type: ignore[no-untyped-def]
    """Position + velocity stages of MuJoCo's last step plus one CHOLMOD factorisation (numeric,
    symbolic analysis reused) of that step's effective metric, in ms (module docstring)."""
    import mujoco

    from converter.inverse.metric import MetricAssembler
    from converter.sparse import SpdSolver

    stages = sum(d.timer[t].duration / max(d.timer[t].number, 1)
                 for t in (mujoco.mjtTimer.mjTIMER_POSITION, mujoco.mjtTimer.mjTIMER_VELOCITY))
    scratch = mujoco.MjData(m)
    scratch.qpos[:], scratch.qvel[:], scratch.act[:], scratch.ctrl[:] = d.qpos, d.qvel, d.act, d.ctrl
    mujoco.mj_forward(m, scratch)
    metric = MetricAssembler(m).assemble(scratch)
    solver = SpdSolver("cholmod")
    solver.factorize(metric)  # symbolic analysis
    factor_s = []
    for _ in range(3):
        t0 = time.perf_counter()
        solver.factorize(metric)
        factor_s.append(time.perf_counter() - t0)
    return float(stages * 1e3 + np.median(factor_s) * 1e3)


def _vowel_a(h):  # type: ignore[no-untyped-def]
    """The /a/ activation program (scenarios/vowel_a.toml) on a model handle."""
    from converter.sim.scenario import compile_program, load_scenario

    return compile_program(load_scenario(ROOT / "scenarios" / "vowel_a.toml"), h.index, h.actuator_id, h.model.nu)


def _run_program(m, prog, steps: int):  # type: ignore[no-untyped-def]
    """Step ``steps`` times from rest under ``prog``: (step times s, final data, constraint-stage
    share of the step time, largest nefc)."""
    import mujoco

    d = mujoco.MjData(m)
    times, nefc, niter = [], 0, 0
    for _ in range(steps):
        d.ctrl[:] = prog.controls(d.time + m.opt.timestep)
        t0 = time.perf_counter()
        mujoco.mj_step(m, d)
        times.append(time.perf_counter() - t0)
        nefc = max(nefc, d.nefc)
        niter = max(niter, int(d.solver_niter[0]))
    t = d.timer
    share = t[mujoco.mjtTimer.mjTIMER_CONSTRAINT].duration / max(t[mujoco.mjtTimer.mjTIMER_STEP].duration, 1e-12)
    per_step = {name: 1e3 * t[timer].duration / max(t[timer].number, 1) for name, timer in (
        ("position_ms", mujoco.mjtTimer.mjTIMER_POSITION), ("velocity_ms", mujoco.mjtTimer.mjTIMER_VELOCITY),
        ("constraint_ms", mujoco.mjtTimer.mjTIMER_CONSTRAINT), ("actuation_ms", mujoco.mjtTimer.mjTIMER_ACTUATION))}
    stats = {**per_step, "max_newton_iterations": niter, "max_nefc": nefc,
             "cnstrfull_warnings": int(d.warning[mujoco.mjtWarning.mjWARN_CNSTRFULL].number)}
    return np.array(times), d, share, nefc, stats


def sweep(rounds: int = 3) -> None:
    import mujoco

    from converter.mjcf.export import load_index, load_model, write_model_folder
    from converter.sim.forward import ModelHandle
    from converter.template import build_template

    with tempfile.TemporaryDirectory() as tmp:
        folder = write_model_folder(build_template("jaw_hyoid_tongue"), Path(tmp) / "m")
        prog = _vowel_a(ModelHandle(load_model(folder), load_index(folder)))

        def model(dt: float, constraints: bool, iterations: int | None):  # type: ignore[no-untyped-def]
            m = load_model(folder)
            m.opt.timestep = dt
            if not constraints:
                m.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONSTRAINT
            if iterations is not None:
                m.opt.iterations = iterations
            return m

        _, ref, _, _, _ = _run_program(model(0.002, True, None), prog, round(0.4 / 0.002))
        # (dt, constraints, iteration cap): None = the exported model's cap; 100 = MuJoCo's default,
        # which is also what a constraint-free step needs (it is then the M+K CG itself)
        configs = [(0.005, True, 100), (0.005, True, None), (0.01, True, None), (0.02, True, None),
                   (0.005, False, 100), (0.01, False, 100), (0.02, False, 100)]
        times: dict = {c: [] for c in configs}
        rows: dict = {}
        for _ in range(rounds):  # interleaved rounds, best median: the machine's speed drifts
            for c in configs:
                t, d, share, nefc, _ = _run_program(model(*c), prog, round(0.4 / c[0]))
                times[c].append(float(np.median(t) * 1e3))
                rows[c] = (d, share, nefc)
        print("/a/ on jaw_hyoid_tongue, 0.4 s; node error = end-posture flex vertex distance to the dt 2 ms run;")
        print(f"ms/step = best of {rounds} interleaved runs' medians")
        print(f"{'dt ms':>6} {'constraints':>11} {'iter cap':>8} {'ms/step':>8} {'RTF':>6} {'max nefc':>8} {'constr %':>8} "
              f"{'err mean mm':>11} {'err max mm':>10}")
        for c in configs:
            d, share, nefc = rows[c]
            err = np.linalg.norm(d.flexvert_xpos - ref.flexvert_xpos, axis=1) * 1e3
            ms = min(times[c])
            cap = c[2] if c[2] is not None else model(*c).opt.iterations
            print(f"{c[0] * 1e3:>6.0f} {c[1]!s:>11} {cap:>8d} {ms:>8.2f} {c[0] * 1e3 / ms:>6.2f} {nefc:>8d} "
                  f"{share * 100:>8.0f} {err.mean():>11.3f} {err.max():>10.3f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--templates", nargs="+", default=["jaw_hyoid_tongue", "jaw_hyoid_tongue_larynx", "frank"])
    ap.add_argument("--steps", type=int, default=80)
    ap.add_argument("--timestep", type=float, default=0.005)
    ap.add_argument("--dof-orders", nargs="+", default=["amd"], help="writer vertex-body orders (amd, mmd, file)")
    ap.add_argument("--python", nargs="*", default=[], help="other interpreters to run the rows under too")
    ap.add_argument("--rounds", type=int, default=1, help="interleaved rounds per template (best median)")
    ap.add_argument("--sweep", action="store_true", help="timestep/constraint sweep with accuracy (jaw_hyoid_tongue)")
    ap.add_argument("--one", help=argparse.SUPPRESS)
    ap.add_argument("--order", default="amd", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.sweep:
        sweep()
        return
    if args.one:
        print(json.dumps(run_one(args.one, args.steps, args.timestep, args.order)))
        return
    print(f"{'template':<17} {'mujoco':<7} {'order':<5} {'nv':>6} {'ms/step':>8} {'RTF':>5} {'pos':>6} {'vel':>5} "
          f"{'constr':>6} {'floor':>6} {'/floor':>6} {'iter':>4} {'full':>4} {'err mm':>11} {'export s':>8} {'peak MB':>7}")
    for t in args.templates:
        rows = [(py, order) for py in [sys.executable, *args.python] for order in args.dof_orders]
        best: dict = {}
        for _ in range(args.rounds):
            for py, order in rows:
                proc = subprocess.run([py, __file__, "--one", t, "--steps", str(args.steps), "--timestep",
                                       str(args.timestep), "--order", order], capture_output=True, text=True)
                if proc.returncode != 0:
                    print(f"{t:<17} {py} {order}: failed: {proc.stderr.strip().splitlines()[-1:]}")
                    continue
                r = json.loads(proc.stdout.strip().splitlines()[-1])
                if (py, order) not in best or r["ms_per_step_median"] < best[(py, order)]["ms_per_step_median"]:
                    best[(py, order)] = r
        for r in best.values():
            print(f"{r['template']:<17} {r['mujoco']:<7} {r['dof_order']:<5} {r['nv']:>6} {r['ms_per_step_median']:>8.2f} "
                  f"{r['realtime_factor']:>5.2f} {r['position_ms']:>6.1f} {r['velocity_ms']:>5.1f} "
                  f"{r['constraint_ms']:>6.1f} {r['floor_ms']:>6.1f} {r['ms_per_step_median'] / r['floor_ms']:>6.2f} "
                  f"{r['max_newton_iterations']:>4d} {r['cnstrfull_warnings']:>4d} "
                  f"{r['node_error_mm_mean']:>5.3f}/{r['node_error_mm_max']:<5.2f} {r['export_s']:>8.1f} "
                  f"{r['peak_rss_mb']:>7.0f}")
    print("ms/step: median (best of the rounds); pos/vel/constr: MuJoCo's stage timers per step (ms); floor: pos + vel"
          " + one CHOLMOD factorisation of the step's metric; iter: largest Newton iteration count; full: steps with"
          " mjWARN_CNSTRFULL; err: end-posture node error against dt 2 ms, mean/max")


if __name__ == "__main__":
    main()
