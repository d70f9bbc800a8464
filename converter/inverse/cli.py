"""``frankmj track``: inverse tracking of a scenario on a model folder (or a freshly exported template)."""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

from converter.errors import InputError


def cmd_track(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from converter.inverse.run import run_inverse, write_outputs
    from converter.inverse.scenario import load_inverse_scenario
    from converter.mjcf.export import load_index, load_model, write_model_folder
    from converter.sim.forward import ModelHandle

    scn = load_inverse_scenario(args.scenario)
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise InputError(f"{out} exists and is not a directory")
    tmp = None
    model_dir = Path(args.model) if args.model else None
    try:
        if model_dir is None:
            from converter.template import build_template

            tmp = tempfile.TemporaryDirectory(prefix="frankmj-model-")
            model_dir = write_model_folder(build_template(scn.base.template), Path(tmp.name) / "model")
        handle = ModelHandle(load_model(model_dir), load_index(model_dir))
        bars: dict[str, tqdm] = {}

        def progress(stage: str, t: float) -> None:
            if stage not in bars:
                bars[stage] = tqdm(total=None, unit="s sim", desc=stage, disable=None, leave=False,
                                   bar_format="{desc}: {n:.3f} s sim [{elapsed}]")
            bars[stage].n = round(t, 6)
            bars[stage].refresh()

        try:
            run = run_inverse(scn, handle, progress=progress)
        finally:
            for b in bars.values():
                b.close()
        files = write_outputs(run, out)
        result = dict(run.summary)
        result["model"] = str(model_dir) if args.model else f"template {scn.base.template} (exported to a temporary folder)"
        result["files"] = [str(f) for f in files]
        (out / "summary.json").write_text(json.dumps(result, indent=2), encoding="utf-8")
    finally:
        if tmp is not None:
            tmp.cleanup()
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        print(f"{scn.name}: mean error {result['mean_error_mm']:.3f} +- {result['sd_error_mm']:.3f} mm "
              f"(end {result['end_mean_error_mm']:.3f} mm); active: {', '.join(result['active_muscles'])}")
        for p, v in result["per_part_mm"].items():
            print(f"  {p}: {v['mean']:.3f} +- {v['sd']:.3f} mm")
        print(f"  wall {result['wall_s']:.1f} s (x{result['realtime_factor']:.3f} real time); wrote {out}/")
    return 0 if result["stable"] else 1


def add_commands(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("track", help="inverse tracking: estimate activations that follow marker targets")
    p.add_argument("scenario", help="scenario TOML with [targets] and [tracking], e.g. scenarios/inverse_a.toml")
    p.add_argument("--model", help="model folder written by export-mjcf (default: export the scenario's template)")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.set_defaults(func=cmd_track)
