"""Cost of one inverse-tracking step (eq. 2.11) on a model: derivative, QP and step, and real-time factor.

Tracks the first ``--steps`` steps of the /a/ recreation (``scenarios/inverse_a.toml``: forward /a/
targets, 35 dorsum + 11 jaw markers, 23 bilateral controls) and prints the wall-clock milliseconds
per inverse step split into

* derivative: ``mj_step1`` + the (nc + 1) ``mj_step2`` secant columns of the affine map
  (:class:`converter.inverse.linearize.FiniteDifferenceLinearizer`), times (1 + relinearize),
* qp: building and solving the box QP (daqp through qpsolvers),
* step: finishing the real step (``mj_step2``) and recording,

with the real-time factor = simulated time / wall time (dt 5 ms). Run::

    FRANKMJ_ARTISYNTH_DIR=/work/shared/artisynth_models /work/venv/bin/python benchmarks/inverse.py \
        [--model DIR] [--steps 10] [--threads 1] [--relinearize 0] [--scenario scenarios/inverse_a.toml]

Without ``--model`` the jaw_hyoid_tongue template is exported to a temporary folder first.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import mujoco
import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", help="model folder (default: export the scenario's template)")
    ap.add_argument("--scenario", default=str(ROOT / "scenarios" / "inverse_a.toml"))
    ap.add_argument("--steps", type=int, default=10, help="inverse steps to time (after the first)")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--relinearize", type=int, default=0)
    ap.add_argument("--start", type=float, default=0.15, help="start tracking at this time of the targets (s)")
    args = ap.parse_args()

    from converter.inverse.scenario import load_inverse_scenario, make_controls, make_targets
    from converter.inverse.tracker import Tracker
    from converter.mjcf.export import load_index, load_model, write_model_folder
    from converter.sim.forward import ModelHandle

    scn = load_inverse_scenario(args.scenario)
    tmp = None
    model_dir = Path(args.model) if args.model else None
    if model_dir is None:
        from converter.template import build_template

        tmp = tempfile.TemporaryDirectory(prefix="frankmj-bench-")
        model_dir = write_model_folder(build_template(scn.base.template), Path(tmp.name) / "model")
    handle = ModelHandle(load_model(model_dir), load_index(model_dir))
    m = handle.model
    h = m.opt.timestep

    t0 = time.perf_counter()
    d = mujoco.MjData(m)
    for _ in range(20):
        mujoco.mj_step(m, d)
    plain = (time.perf_counter() - t0) / 20

    controls = make_controls(scn, handle)
    targets, _ = make_targets(scn, handle)
    # start from the forward state at --start so the timed steps are mid-motion
    d = mujoco.MjData(m)
    k0 = int(round(args.start / h))
    from converter.sim.scenario import compile_program

    program = compile_program(scn.base, handle.index, handle.actuator_id, m.nu)
    for _ in range(k0):
        d.ctrl[:] = program.controls(d.time + h)
        mujoco.mj_step(m, d)
    scn.config.relinearize = args.relinearize
    scn.config.threads = args.threads
    scn.config.end = d.time + (args.steps + 1) * h
    sites = np.array([handle.site_id[s] for s in targets.names])
    tracker = Tracker(m, controls, sites, targets, scn.config)
    res = tracker.run(d)
    tracker.linearizer.close()
    ms = res.timing.per_step_ms()
    out = {
        "model": f"{scn.base.template}: nv {m.nv}, nu {m.nu}",
        "controls": controls.n, "markers": targets.n, "steps": res.timing.n_steps,
        "relinearize": args.relinearize, "threads": args.threads,
        "plain_mj_step_ms": round(1e3 * plain, 2),
        "ms_per_inverse_step": {k: round(v, 2) for k, v in ms.items()},
        "derivative_columns_per_step": (controls.n + 1) * (1 + args.relinearize),
        "realtime_factor": round(1e3 * h / ms["total"], 4),
        "plain_forward_realtime_factor": round(h / plain, 3),
        "mean_error_mm": round(1e3 * float(res.errors[1:].mean()), 4),
    }
    print(json.dumps(out, indent=2))
    if tmp is not None:
        tmp.cleanup()


if __name__ == "__main__":
    main()
