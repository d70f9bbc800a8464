"""``frankmj simulate``: run a scenario headless on a model folder (or a freshly exported template)."""

from __future__ import annotations

import argparse
import json
import os
import tempfile
from pathlib import Path

from converter.errors import InputError


def _progress(total: float):
    from tqdm import tqdm

    bar = tqdm(total=round(total, 6), unit="s sim", bar_format="{l_bar}{bar}| {n:.3f}/{total:.3f} s [{elapsed}]",
               disable=None, leave=False)

    def update(t: float) -> None:
        bar.n = min(round(t, 6), bar.total)
        bar.refresh()

    return update, bar


def cmd_simulate(args: argparse.Namespace) -> int:
    from converter.mjcf.export import load_index, load_model, write_model_folder
    from converter.sim.forward import ModelHandle, simulate, summary
    from converter.sim.render import render_state
    from converter.sim.scenario import compile_program, load_scenario

    scenario = load_scenario(args.scenario)
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise InputError(f"{out} exists and is not a directory")
    model_dir = Path(args.model) if args.model else None
    tmp = None
    if model_dir is None:
        from converter.template import build_template

        tmp = tempfile.TemporaryDirectory(prefix="frankmj-model-")
        model_dir = write_model_folder(build_template(scenario.template), Path(tmp.name) / "model")
    handle = ModelHandle(load_model(model_dir), load_index(model_dir))
    program = compile_program(scenario, handle.index, handle.actuator_id, handle.model.nu)
    update, bar = _progress(scenario.protocol.end)
    try:
        traj = simulate(handle, program, progress=update)
    finally:
        bar.close()
    result = summary(handle, traj, program)
    out.mkdir(parents=True, exist_ok=True)
    partial = out / "trajectory.part.npz"
    traj.save(partial)
    os.replace(partial, out / "trajectory.npz")  # atomic: never a half-written trajectory
    if not args.no_render:
        result["images"] = [str(p) for p in render_state(handle.model, traj.qpos[-1], out, "end")]
    result["scenario"] = scenario.name
    result["model"] = str(model_dir) if args.model else f"template {scenario.template} (exported to a temporary folder)"
    (out / "summary.json").write_text(json.dumps(result, indent=2), encoding="utf-8")
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        print(f"{scenario.name}: stable={result['stable']} t_end={result['t_end']:.3f} s wall={result['wall_s']:.1f} s "
              f"(x{result['realtime_factor']:.2f} real time); inverted tets {result['inverted_tets']}")
        for k in ("incisor_displacement_m", "tongue_dorsum_displacement_m"):
            if k in result:
                print(f"  {k}: {[round(v * 1e3, 2) for v in result[k]]} mm")
        print(f"  wrote {out}/trajectory.npz, summary.json" + (", end_*.png" if not args.no_render else ""))
    if tmp is not None:
        tmp.cleanup()
    return 0 if result["stable"] else 1


def add_commands(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("simulate", help="run a scenario file headless (forward dynamics)")
    p.add_argument("scenario", help="scenario TOML, e.g. scenarios/vowel_a.toml")
    p.add_argument("--model", help="model folder written by export-mjcf (default: export the scenario's template)")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.add_argument("--no-render", action="store_true", help="skip the end-posture PNGs")
    p.set_defaults(func=cmd_simulate)
