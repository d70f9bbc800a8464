"""Forward-simulation speed: ms per step, real-time factor (one thread) and peak memory.

Usage::

    FRANKMJ_ARTISYNTH_DIR=../shared/artisynth_models python benchmarks/forward.py [--templates jaw_hyoid_tongue frank]
        [--steps 80] [--timestep 0.005]

For each template preset it exports a model folder to a temporary directory, then runs the vowel /a/
activation program (scenarios/vowel_a.toml) for ``--steps`` steps and prints the median and 90th
percentile step time, the real-time factor and the process's peak resident memory. Run each
template in its own process (the default) so the memory figure is per model.

``--sweep`` instead runs /a/ on jaw_hyoid_tongue at several timesteps, with and without the
constraint stage (TMJ guide equality, joint limits, tongue-bone contacts), and with MuJoCo's default
solver iteration cap (100) beside the exported models' cap (``converter.mjcf.writer.NEWTON_ITERATIONS``),
and prints the cost, the real-time factor, the share of MuJoCo's constraint stage and the end-posture
node error against a dt = 2 ms reference run: the accuracy each speed setting costs. The rows run
interleaved, three rounds, best median (the machine's speed drifts over minutes).
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def run_one(template: str, steps: int, timestep: float) -> dict:
    from converter.mjcf.export import load_index, load_model, write_model_folder
    from converter.mjcf.writer import WriterOptions
    from converter.sim.forward import ModelHandle
    from converter.template import build_template

    t0 = time.perf_counter()
    tpl = build_template(template)
    t_build = time.perf_counter() - t0
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        folder = write_model_folder(tpl, Path(tmp) / "m", WriterOptions(timestep=timestep))
        t_export = time.perf_counter() - t0
        h = ModelHandle(load_model(folder), load_index(folder))
    m = h.model
    times, d, _, _ = _run_program(m, _vowel_a(h), steps)
    return {
        "template": template, "nq": m.nq, "nv": m.nv, "nu": m.nu, "nflexvert": m.nflexvert,
        "timestep_s": m.opt.timestep, "steps": steps,
        "ms_per_step_median": float(np.median(times) * 1e3), "ms_per_step_p90": float(np.percentile(times, 90) * 1e3),
        "realtime_factor": float(m.opt.timestep / np.median(times)),
        "template_build_s": t_build, "export_s": t_export,
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
        "finite": bool(np.isfinite(d.qpos).all()),
    }


def _vowel_a(h):  # type: ignore[no-untyped-def]
    """The /a/ activation program (scenarios/vowel_a.toml) on a model handle."""
    from converter.sim.scenario import compile_program, load_scenario

    return compile_program(load_scenario(ROOT / "scenarios" / "vowel_a.toml"), h.index, h.actuator_id, h.model.nu)


def _run_program(m, prog, steps: int):  # type: ignore[no-untyped-def]
    """Step ``steps`` times from rest under ``prog``: (step times s, final data, constraint-stage
    share of the step time, largest nefc)."""
    import mujoco

    d = mujoco.MjData(m)
    times, nefc = [], 0
    for _ in range(steps):
        d.ctrl[:] = prog.controls(d.time + m.opt.timestep)
        t0 = time.perf_counter()
        mujoco.mj_step(m, d)
        times.append(time.perf_counter() - t0)
        nefc = max(nefc, d.nefc)
    t = d.timer
    share = t[mujoco.mjtTimer.mjTIMER_CONSTRAINT].duration / max(t[mujoco.mjtTimer.mjTIMER_STEP].duration, 1e-12)
    return np.array(times), d, share, nefc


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

        _, ref, _, _ = _run_program(model(0.002, True, None), prog, round(0.4 / 0.002))
        # (dt, constraints, iteration cap): None = the exported model's cap; 100 = MuJoCo's default,
        # which is also what a constraint-free step needs (it is then the M+K CG itself)
        configs = [(0.005, True, 100), (0.005, True, None), (0.01, True, None), (0.02, True, None),
                   (0.005, False, 100), (0.01, False, 100), (0.02, False, 100)]
        times: dict = {c: [] for c in configs}
        rows: dict = {}
        for _ in range(rounds):  # interleaved rounds, best median: the machine's speed drifts
            for c in configs:
                t, d, share, nefc = _run_program(model(*c), prog, round(0.4 / c[0]))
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
    ap.add_argument("--templates", nargs="+", default=["jaw_hyoid_tongue", "frank"])
    ap.add_argument("--steps", type=int, default=80)
    ap.add_argument("--timestep", type=float, default=0.005)
    ap.add_argument("--sweep", action="store_true", help="timestep/constraint sweep with accuracy (jaw_hyoid_tongue)")
    ap.add_argument("--one", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.sweep:
        sweep()
        return
    if args.one:
        print(json.dumps(run_one(args.one, args.steps, args.timestep)))
        return
    print(f"{'template':<18} {'nv':>6} {'nu':>5} {'dt ms':>6} {'ms/step':>8} {'p90':>7} {'RTF':>6} {'export s':>8} {'peak MB':>8}")
    for t in args.templates:
        out = subprocess.run([sys.executable, __file__, "--one", t, "--steps", str(args.steps), "--timestep", str(args.timestep)],
                             capture_output=True, text=True, check=True).stdout.strip().splitlines()[-1]
        r = json.loads(out)
        print(f"{r['template']:<18} {r['nv']:>6} {r['nu']:>5} {r['timestep_s'] * 1e3:>6.1f} {r['ms_per_step_median']:>8.2f} "
              f"{r['ms_per_step_p90']:>7.2f} {r['realtime_factor']:>6.2f} {r['export_s']:>8.1f} {r['peak_rss_mb']:>8.0f}")


if __name__ == "__main__":
    main()
