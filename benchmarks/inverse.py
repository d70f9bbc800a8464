"""Cost of one inverse-tracking step (eq. 2.11) on a model: derivative, QP and step, and real-time factor.

Tracks the /a/ recreation (``scenarios/inverse_a.toml``: forward /a/ targets recorded at the model's
dt, 35 dorsum + 11 jaw markers, 22 bilateral controls) for ``--steps`` steps from the forward state at
``--start`` (mid-motion), and prints the wall-clock milliseconds per inverse step split into

* derivative: the linearisation: the site Jacobians, the base point (``mj_copyData`` + ``mj_step2``
  at the previous activations on a scratch copy) and, for ``--derivative analytic``, the assembly
  of MuJoCo's effective metric, its sparse factorisation and the column solves (amortised over
  ``--reuse`` steps); for ``--derivative fd`` the (nc + 1) ``mj_step2`` secant columns (the base
  point is the first);
* qp: building and solving the box QP (daqp through qpsolvers);
* step: the real step, ``mj_step1`` (kinematics, collisions, metric build) before the linearisation
  and ``mj_step2`` with the chosen activations after the QP, and the prediction check,

the real-time factor (simulated time / wall time, and from the process CPU time), and the accuracy
of the run: mean marker error over the tracked steps, and the mean velocity prediction error. ``--dt`` overrides the model's
time step for the tracking (the targets stay those recorded at the model's own dt), which shows
the accuracy cost of a larger step. Run::

    FRANKMJ_ARTISYNTH_DIR=/work/shared/artisynth_models python benchmarks/inverse.py \\
        [--model DIR] [--steps 20] [--derivative analytic|fd] [--reuse 1] [--dt 0.01] \\
        [--backend auto|cholmod|splu] [--relinearize 0] [--compare]

``--compare`` runs a fixed set of configurations one after another (same machine, same load) and
prints one line each. Without ``--model`` the jaw_hyoid_tongue template is exported to a temporary
folder first. Timings on a shared machine are noisy: the script prints the load average.
"""

from __future__ import annotations

import argparse
import copy
import json
import os
import tempfile
import time
from pathlib import Path

# single-threaded BLAS (numpy, CHOLMOD): MuJoCo is single-threaded too, and on a shared 2-core box idle
# BLAS worker threads only compete with it; this also makes the process CPU time below meaningful
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import mujoco
import numpy as np

ROOT = Path(__file__).resolve().parents[1]

COMPARE = [
    {"derivative": "fd", "dt": None, "reuse": 1},
    {"derivative": "analytic", "dt": None, "reuse": 1},
    {"derivative": "analytic", "dt": None, "reuse": 4},
    {"derivative": "analytic", "dt": 0.01, "reuse": 1},
    {"derivative": "analytic", "dt": 0.01, "reuse": 4},
    {"derivative": "analytic", "dt": 0.02, "reuse": 4},
]


def run_one(handle, scn, targets, controls, program, *, derivative: str, reuse: int, dt: float | None,
            backend: str, relinearize: int, steps: int, start: float, threads: int, presolve: bool = True) -> dict:
    from converter.inverse.tracker import Tracker

    m = handle.model
    h0 = float(m.opt.timestep)
    d = mujoco.MjData(m)
    for _ in range(int(round(start / h0))):  # the forward /a/ state at `start`, at the model's dt
        d.ctrl[:] = program.controls(d.time + h0)
        mujoco.mj_step(m, d)
    cfg = copy.deepcopy(scn.config)
    cfg.derivative, cfg.reuse, cfg.factor_backend = derivative, reuse, backend
    cfg.relinearize, cfg.threads, cfg.presolve = relinearize, threads, presolve
    h = dt or h0
    cfg.end = d.time + (steps + 1) * h
    sites = np.array([handle.site_id[s] for s in targets.names])
    saved = m.opt.timestep
    try:
        m.opt.timestep = h
        tracker = Tracker(m, controls, sites, targets, cfg)
        # split of the derivative time, accumulated from the linearizer after every step
        parts = {"jacobian": 0.0, "base": 0.0, "assemble": 0.0, "factor": 0.0, "solve": 0.0, "columns": 0.0}
        lin = tracker.linearizer
        inner = lin.linearize

        def timed(*a, **k):
            out = inner(*a, **k)
            t = lin.timing
            parts["jacobian"] += t.step1_s  # (the tracker runs mj_step1 itself: here only the site Jacobians)
            if hasattr(t, "base_s"):
                for key in ("base", "assemble", "factor", "solve"):
                    parts[key] += getattr(t, key + "_s")
            else:
                parts["columns"] += t.columns_s
            return out

        lin.linearize = timed
        a_prev = controls.activations_from_ctrl(np.asarray(d.ctrl))
        cpu0, wall0 = time.process_time(), time.perf_counter()
        res = tracker.run(d, a0=np.clip(a_prev, 0, 1))
        cpu, wall = time.process_time() - cpu0, time.perf_counter() - wall0
        lin.close()
    finally:
        m.opt.timestep = saved
    n = max(res.timing.n_tracked, 1)
    ms = res.timing.per_step_ms()
    split = {k: round(1e3 * v / n, 2) for k, v in parts.items() if v > 0}
    return {
        "derivative": derivative, "reuse": reuse, "dt_ms": round(1e3 * h, 3), "relinearize": relinearize,
        "backend": backend if derivative == "analytic" else None, "steps": res.timing.n_tracked,
        "ms_per_inverse_step": {k: round(v, 2) for k, v in ms.items()},
        "derivative_split_ms": split,
        "linearizations": res.timing.n_linearizations, "derivative_refreshes": res.timing.n_refreshes,
        # steps MuJoCo finished at zero solver iterations (the presolved warm start certified)
        "certified_steps": {"real": res.timing.n_certified, "base": int(getattr(lin, "certified", 0))},
        "presolve": vars(lin.presolve_stats) if getattr(lin, "presolve_stats", None) is not None else None,
        "realtime_factor": round(1e3 * h / ms["total"], 4),
        # the same from the process CPU time of the whole loop (recording included): what an idle
        # machine would give, less sensitive to the other jobs on a shared box
        "cpu_ms_per_step": round(1e3 * cpu / n, 2),
        "realtime_factor_cpu": round(h * n / cpu, 4) if cpu > 0 else None,
        "wall_ms_per_step": round(1e3 * wall / n, 2),
        "mean_error_mm": round(1e3 * float(res.errors[1:].mean()), 4),
        "max_error_mm": round(1e3 * float(res.errors[1:].max()), 4),
        "mean_velocity_prediction_error_mm_s": round(1e3 * float(res.prediction_error[1:].mean()), 4),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", help="model folder (default: export the scenario's template)")
    ap.add_argument("--scenario", default=str(ROOT / "scenarios" / "inverse_a.toml"))
    ap.add_argument("--steps", type=int, default=20, help="inverse steps to time")
    ap.add_argument("--derivative", default="analytic", choices=["analytic", "fd"])
    ap.add_argument("--reuse", type=int, default=1, help="analytic: refactor B every REUSE steps")
    ap.add_argument("--dt", type=float, default=None, help="tracking time step (s); default the model's")
    ap.add_argument("--backend", default="auto", choices=["auto", "cholmod", "splu"])
    ap.add_argument("--threads", type=int, default=1, help="fd: worker threads for the columns")
    ap.add_argument("--relinearize", type=int, default=0)
    ap.add_argument("--start", type=float, default=0.15, help="start at this time of the forward /a/ run (s)")
    ap.add_argument("--compare", action="store_true", help="run the fixed comparison set")
    args = ap.parse_args()

    from converter.inverse.scenario import (
        load_inverse_scenario,
        make_controls,
        make_targets,
    )
    from converter.mjcf.export import load_index, load_model, write_model_folder
    from converter.sim.forward import ModelHandle
    from converter.sim.scenario import compile_program
    from converter.sparse import cholmod_available

    scn = load_inverse_scenario(args.scenario)
    tmp = None
    model_dir = Path(args.model) if args.model else None
    if model_dir is None:
        from converter.template import build_template

        tmp = tempfile.TemporaryDirectory(prefix="frankmj-bench-")
        model_dir = write_model_folder(build_template(scn.base.template), Path(tmp.name) / "model")
    handle = ModelHandle(load_model(model_dir), load_index(model_dir))
    m = handle.model

    d = mujoco.MjData(m)
    for _ in range(5):
        mujoco.mj_step(m, d)
    t0, c0 = time.perf_counter(), time.process_time()
    for _ in range(20):
        mujoco.mj_step(m, d)
    plain, plain_cpu = (time.perf_counter() - t0) / 20, (time.process_time() - c0) / 20

    controls = make_controls(scn, handle)
    targets, _ = make_targets(scn, handle)
    program = compile_program(scn.base, handle.index, handle.actuator_id, m.nu)
    configs = COMPARE if args.compare else [{"derivative": args.derivative, "dt": args.dt, "reuse": args.reuse}]
    head = {
        "model": f"{scn.base.template}: nv {m.nv}, nu {m.nu}, dt {1e3 * m.opt.timestep:g} ms",
        "controls": controls.n, "markers": targets.n,
        "cholmod_available": cholmod_available(),
        "plain_mj_step_ms": round(1e3 * plain, 2),
        "plain_mj_step_cpu_ms": round(1e3 * plain_cpu, 2),
        "plain_forward_realtime_factor": round(float(m.opt.timestep) / plain, 3),
        "load_average": [round(x, 2) for x in os.getloadavg()],
    }
    print(json.dumps(head))
    for c in configs:
        out = run_one(handle, scn, targets, controls, program, derivative=c["derivative"], reuse=c["reuse"],
                      dt=c["dt"], backend=args.backend, relinearize=args.relinearize, steps=args.steps,
                      start=args.start, threads=args.threads)
        out["load_average"] = [round(x, 2) for x in os.getloadavg()]
        print(json.dumps(out), flush=True)
    if tmp is not None:
        tmp.cleanup()


if __name__ == "__main__":
    main()
