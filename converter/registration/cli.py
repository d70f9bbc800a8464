"""``frankmj bench-registration synthetic|real --out DIR [--json]`` (wired in by ``converter.cli``)."""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable

from converter.registration.timing import ProgressFn


def _bar() -> tuple[ProgressFn, Callable[[], None]]:
    """A tqdm progress callback (one bar per stage) and a function closing the bars."""
    from tqdm import tqdm

    bars: dict[str, tqdm] = {}

    def progress(stage: str, done: int, total: int) -> None:
        bar = bars.get(stage)
        if bar is None:
            bar = bars[stage] = tqdm(total=total, desc=stage, leave=False)
        bar.total = max(bar.total or 0, total)
        bar.n = done
        bar.refresh()

    def close() -> None:
        for b in bars.values():
            b.close()

    return progress, close


def handler(args: argparse.Namespace) -> int:
    from converter.registration import experiments

    out = experiments.check_out_dir(args.out)
    progress, close = _bar()
    try:
        if args.case == "synthetic":
            result = experiments.run_synthetic(out, progress=progress)
            table = experiments.synthetic_table(result)
            summary: object = {k: {kk: vv for kk, vv in v.items() if kk != "levels"} if isinstance(v, dict) else v for k, v in result.items()}
        else:
            result = experiments.run_real(out, progress=progress, peers=not args.no_peers)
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
    p.add_argument("--out", required=True, help="output folder (created)")
    p.add_argument("--json", action="store_true", help="print the final values as JSON instead of a table")
    p.add_argument("--no-peers", action="store_true", help="real case: skip nricp / pycpd")
    p.set_defaults(func=handler)
