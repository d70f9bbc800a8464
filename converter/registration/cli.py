"""``frankmj bench-registration synthetic|real --out DIR [--json]`` (wired in by ``converter.cli``)."""

from __future__ import annotations

import argparse
import json

from converter.cli_options import add_out_options


def handler(args: argparse.Namespace) -> int:
    from converter.outdir import OutputFolder
    from converter.progress import stage_bars, wanted
    from converter.registration import experiments

    out = OutputFolder(args.out, "bench-registration", force=args.force)
    progress, close = stage_bars(wanted(args.json))
    try:
        with out.writing() as staging:
            if args.case == "synthetic":
                result = experiments.run_synthetic(staging, progress=progress)
                table = experiments.synthetic_table(result)
                summary: object = {k: {kk: vv for kk, vv in v.items() if kk != "levels"} if isinstance(v, dict) else v for k, v in result.items()}
            else:
                result = experiments.run_real(staging, progress=progress, peers=not args.no_peers)
                table = experiments.real_table(result)
                summary = result["rows"]
    finally:
        close()
    print(json.dumps(summary, indent=2, default=float) if args.json else table)
    return 0


def add_commands(subparsers: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Add ``bench-registration`` to a ``frankmj`` subparsers object."""
    p = subparsers.add_parser(
        "bench-registration",
        help="run the registration experiments (thesis §3.1.5 synthetic, §3.2.6 real)",
        description="Run SPFFD against its baselines; writes CSV/PNG/JSON into --out.",
    )
    p.add_argument("case", choices=["synthetic", "real"])
    add_out_options(p)
    p.add_argument("--json", action="store_true", help="print the final values as JSON instead of a table")
    p.add_argument("--no-peers", action="store_true", help="real case: skip nricp / pycpd")
    p.set_defaults(func=handler)
