"""Forward-simulation speed: ms per step, real-time factor (one thread) and peak memory.

Usage::

    FRANKMJ_ARTISYNTH_DIR=../shared/artisynth_models python benchmarks/forward.py [--templates jaw_hyoid_tongue frank]
        [--steps 80] [--timestep 0.005]

For each template preset it exports a model folder to a temporary directory, then runs the vowel /a/
activation program (scenarios/vowel_a.toml) for ``--steps`` steps and prints the median and 90th
percentile step time, the real-time factor and the process's peak resident memory. Run each
template in its own process (the default) so the memory figure is per model.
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

ROOT = Path(__file__).resolve().parents[1]


def run_one(template: str, steps: int, timestep: float) -> dict:
    import mujoco
    import numpy as np

    from converter.mjcf.export import load_index, load_model, write_model_folder
    from converter.mjcf.writer import WriterOptions
    from converter.sim.forward import ModelHandle
    from converter.sim.scenario import compile_program, load_scenario
    from converter.template import build_template

    t0 = time.perf_counter()
    tpl = build_template(template)
    t_build = time.perf_counter() - t0
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        folder = write_model_folder(tpl, Path(tmp) / "m", WriterOptions(timestep=timestep))
        t_export = time.perf_counter() - t0
        h = ModelHandle(load_model(folder), load_index(folder))
    scenario = load_scenario(ROOT / "scenarios" / "vowel_a.toml")
    program = compile_program(scenario, h.index, h.actuator_id, h.model.nu)
    m, d = h.model, mujoco.MjData(h.model)
    times = []
    for _ in range(steps):
        d.ctrl[:] = program.controls(d.time + m.opt.timestep)
        t0 = time.perf_counter()
        mujoco.mj_step(m, d)
        times.append(time.perf_counter() - t0)
    times = np.array(times)
    return {
        "template": template, "nq": m.nq, "nv": m.nv, "nu": m.nu, "nflexvert": m.nflexvert,
        "timestep_s": m.opt.timestep, "steps": steps,
        "ms_per_step_median": float(np.median(times) * 1e3), "ms_per_step_p90": float(np.percentile(times, 90) * 1e3),
        "realtime_factor": float(m.opt.timestep / np.median(times)),
        "template_build_s": t_build, "export_s": t_export,
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
        "finite": bool(np.isfinite(d.qpos).all()),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--templates", nargs="+", default=["jaw_hyoid_tongue", "frank"])
    ap.add_argument("--steps", type=int, default=80)
    ap.add_argument("--timestep", type=float, default=0.005)
    ap.add_argument("--one", help=argparse.SUPPRESS)
    args = ap.parse_args()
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
