"""``frankmj simulate``: run a scenario headless on a model folder (or a freshly exported template)."""

from __future__ import annotations

import argparse
import json
import os
import tempfile
from pathlib import Path

from converter.errors import InputError
from converter.mjcf.cli import add_timestep_option


def _progress(total: float):
    from tqdm import tqdm

    bar = tqdm(total=round(total, 6), unit="s sim", bar_format="{l_bar}{bar}| {n:.3f}/{total:.3f} s [{elapsed}]",
               disable=None, leave=False)

    def update(t: float) -> None:
        bar.n = min(round(t, 6), bar.total)
        bar.refresh()

    return update, bar


def run_scenario(scenario_path: str | Path, model_dir: str | Path | None, out: str | Path,
                 render: bool = True, timestep: float | None = None, any_template: bool = False) -> dict:
    """Run one scenario headless and write ``trajectory.npz``, ``summary.json`` and end-posture PNGs.

    Without ``model_dir`` the scenario's template is exported to a temporary folder first.
    ``timestep`` (s) overrides the model's time step for this run. A scenario that names its template
    runs on a model folder of another template only with ``any_template``
    (:func:`converter.sim.scenario.check_template`).
    """
    from converter.mjcf.export import load_index, load_model, write_model_folder
    from converter.mjcf.writer import check_timestep
    from converter.sim.forward import ModelHandle, simulate, summary
    from converter.sim.render import render_state
    from converter.sim.scenario import check_template, compile_program, load_scenario

    scenario = load_scenario(scenario_path)
    if timestep is not None:
        timestep = check_timestep(timestep, "--timestep")
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise InputError(f"{out} exists and is not a directory")
    with tempfile.TemporaryDirectory(prefix="frankmj-model-") as tmp:
        if model_dir is None:
            from converter.template import build_template

            folder = write_model_folder(build_template(scenario.template), Path(tmp) / "model")
        else:
            folder = Path(model_dir)
        index = load_index(folder)
        check_template(scenario, index, folder, any_template)
        handle = ModelHandle(load_model(folder), index)
    if timestep is not None:
        handle.model.opt.timestep = timestep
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
    if render:
        result["images"] = [str(p) for p in render_state(handle.model, traj.qpos[-1], out, "end")]
    result["scenario"] = scenario.name
    result["timestep_s"] = float(handle.model.opt.timestep)
    result["model"] = str(model_dir) if model_dir else f"template {scenario.template} (exported to a temporary folder)"
    (out / "summary.json").write_text(json.dumps(result, indent=2), encoding="utf-8")
    return result


def print_summary(result: dict, out: str | Path) -> None:
    print(f"{result['scenario']}: stable={result['stable']} t_end={result['t_end']:.3f} s wall={result['wall_s']:.1f} s "
          f"(x{result['realtime_factor']:.2f} real time); inverted tets {result['inverted_tets']}")
    for k in ("incisor_displacement_m", "tongue_dorsum_displacement_m"):
        if k in result:
            print(f"  {k[:-2]}: {[round(v * 1e3, 2) for v in result[k]]} mm (x posterior, y right, z up)")
    if result.get("dropped_absent_muscles"):
        print(f"  not in this model, dropped: {', '.join(result['dropped_absent_muscles'])}")
    if result.get("steps_at_iteration_cap"):
        print(f"  warning: {result['steps_at_iteration_cap']} steps ended at the solver's iteration cap without "
              f"converging; the motion depends on opt.iterations (README, Speed: known limitation)")
    print(f"  wrote {out}/trajectory.npz, summary.json" + (", " + ", ".join(Path(p).name for p in result["images"]) if result.get("images") else ""))


def cmd_simulate(args: argparse.Namespace) -> int:
    result = run_scenario(args.scenario, args.model, args.out, render=not args.no_render, timestep=args.timestep,
                          any_template=args.any_template)
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        print_summary(result, args.out)
    return 0 if result["stable"] else 1


def add_any_template_option(p: argparse.ArgumentParser) -> None:
    """``--any-template``: run a scenario on a model folder of another template than it names."""
    p.add_argument("--any-template", action="store_true",
                   help="run the scenario even if --model is a model of another template than its [scenario] template")


def add_commands(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("simulate", help="run a scenario file headless (forward dynamics)")
    p.add_argument("scenario", help="scenario TOML, e.g. scenarios/vowel_a.toml")
    p.add_argument("--model", help="model folder written by export-mjcf (default: export the scenario's template)")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.add_argument("--no-render", action="store_true", help="skip the end-posture PNGs")
    add_any_template_option(p)
    add_timestep_option(p, "the simulation's")
    p.set_defaults(func=cmd_simulate)
