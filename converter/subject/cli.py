"""``frankmj build-subject SUBJECT/subject.toml --out DIR [--json]``: a subject-specific model folder.

Register with ``converter.cli._add_optional_commands`` (module name ``converter.subject.cli``).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from converter.mjcf.cli import add_timestep_option


def cmd_build_subject(args: argparse.Namespace) -> int:
    from converter.mjcf.writer import WriterOptions
    from converter.subject.pipeline import BuildOptions, build_subject

    writer = None if args.timestep is None else WriterOptions(timestep=args.timestep)
    if args.simulate:  # a bad scenario must not cost a whole build
        from converter.sim.scenario import load_scenario

        load_scenario(args.simulate)
    result, folder = build_subject(args.subject, args.out, BuildOptions(settings=args.settings, writer=writer))
    summary = result.summary(str(folder / "model.xml"))
    stable = None
    if args.simulate:
        from converter.sim.cli import run_scenario

        sim = run_scenario(args.simulate, folder, folder / "report" / Path(args.simulate).stem, render=False)
        stable = bool(sim["stable"])
        summary["simulation"] = {"scenario": sim.get("scenario"), "stable": stable, "inverted_tets": sim.get("inverted_tets")}
    (folder / "report" / "summary.json").write_text(json.dumps(summary, indent=1), encoding="utf-8")
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        a = summary["alignment"]
        print(f"{result.subject.name}: aligned on {a['reference']} (scale {a['scale']:.3f}, residual {a['residual_mm']:.2f} mm)")
        for n, o in result.subject.organs.items():
            if o.repairs:
                print(f"  {n:12s} surface repaired: {'; '.join(o.repairs)} (report/inputs.md)")
        for n, r in result.registration.items():
            extra = f"  [{r['region']}; all subject vertices: D_mean {r['d_mean_all_mm']:.2f} mm]" if "d_mean_all_mm" in r else ""
            print(f"  {n:12s} D_mean {r['d_mean_mm']:.2f} mm  D_max {r['d_max_mm']:.2f} mm  sigma {r['sigma_mm']:.2f} mm{extra}")
        for n, q in result.quality.items():
            s, t = q["subject"], q["template"]
            print(f"  {n:12s} eta_mean {s['eta_mean']:.3f} (template {t['eta_mean']:.3f})  eta_min {s['eta_min']:.3f} "
                  f"(template {t['eta_min']:.3f})  #eta<0.1 {s['n_eta_lt_0_1']}  inverted {s['inverted']}")
        if stable is not None:
            print(f"  {Path(args.simulate).stem}: stable={stable}")
        print(f"wrote {folder}/model.xml and {folder}/report/ in {summary['wall_s']:.1f} s")
    return 0 if stable in (None, True) else 1


def add_commands(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("build-subject", help="register the template to a subject's segmentations and write its MJCF folder")
    p.add_argument("subject", help="subject.toml (organ surfaces or label volumes, units, optional landmarks/alignment)")
    p.add_argument("--out", required=True, help="output model folder (replaced atomically; nothing is left on error)")
    p.add_argument("--settings", choices=("fast", "standard"), help="registration settings (default: the subject's, else standard)")
    p.add_argument("--simulate", metavar="SCENARIO", help="also run a scenario on the subject model (e.g. scenarios/vowel_a.toml)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    add_timestep_option(p, "the model's")
    p.set_defaults(func=cmd_build_subject)
