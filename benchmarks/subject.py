"""Wall time of each stage of the subject pipeline (goal: the full pipeline under 60 s on 2 cores).

    python benchmarks/subject.py [SUBJECT.toml] [--settings fast|standard] [--simulate]

Default subject: the Badin fixture (tests/subject/fixtures/badin). Stages: load, template,
alignment, registration (per group, with the engine's own stage split), transfer, export, report
and, with ``--simulate``, the vowel /a/ on the subject model. Output goes to a temporary folder.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared" / "artisynth_models"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("subject", nargs="?", default=str(ROOT / "tests" / "subject" / "fixtures" / "badin" / "subject.toml"))
    ap.add_argument("--settings", choices=("fast", "standard"), default="fast")
    ap.add_argument("--simulate", action="store_true", help="also run scenarios/vowel_a.toml on the subject model")
    args = ap.parse_args()
    if "FRANKMJ_ARTISYNTH_DIR" not in os.environ and SHARED.is_dir():
        os.environ["FRANKMJ_ARTISYNTH_DIR"] = str(SHARED)
    from converter.subject.pipeline import BuildOptions, build_subject

    with tempfile.TemporaryDirectory(prefix="frankmj-subject-bench-") as tmp:
        t0 = time.perf_counter()
        result, folder = build_subject(args.subject, Path(tmp) / "model", BuildOptions(settings=args.settings))
        total = time.perf_counter() - t0
        print(f"subject {result.subject.name} ({args.settings}), {os.cpu_count()} CPUs")
        for stage, sec in result.timings.items():
            print(f"  {stage:14s} {sec:8.2f} s")
        for g in result.groups:
            top = ", ".join(f"{k} {v:.1f}" for k, v in list(g.stages_s.items())[:4])
            print(f"    group {g.name:28s} {g.wall_s:7.2f} s  {g.iterations} iterations, {g.levels} levels ({top})")
        if args.simulate:
            from converter.sim.cli import run_scenario

            t1 = time.perf_counter()
            sim = run_scenario(ROOT / "scenarios" / "vowel_a.toml", folder, Path(tmp) / "vowel_a", render=False)
            print(f"  {'vowel_a':14s} {time.perf_counter() - t1:8.2f} s  stable={sim['stable']}")
        print(f"  {'total':14s} {total:8.2f} s (goal < 60 s)")


if __name__ == "__main__":
    main()
