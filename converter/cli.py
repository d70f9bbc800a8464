"""The ``frankmj`` command line: thin wrappers that parse arguments, call the library, print results.

Every error frankmj raises on purpose (:class:`~converter.errors.FrankmjError`) is printed as one line
``frankmj: error: ...`` with exit status 2; nothing else is written.
"""

from __future__ import annotations

import argparse
import json
import os
import sys

import time
from collections.abc import Sequence

from converter import __version__
from converter.errors import FrankmjError

os.environ.setdefault("MUJOCO_GL", "egl")  # headless rendering; must precede the first mujoco import

DESCRIPTION = """\
frankmj builds MuJoCo models of the human upper airway (jaw, hyoid, tongue, soft palate, face,
airway) from the ArtiSynth FRANK template, registers them to a subject's segmentations, and runs
forward and inverse simulations.

Data: the ArtiSynth model library files are read from $FRANKMJ_ARTISYNTH_DIR (a local copy laid out
like the artisynth_models repository) or downloaded once from the pinned commit.
Units are SI (m, kg, s) everywhere; the frame is Badin's (+x posterior, +y right, +z up).
"""


def _print_json(obj: object) -> None:
    print(json.dumps(obj, indent=2, sort_keys=False))


def cmd_template_report(args: argparse.Namespace) -> int:
    from converter.template import build_template
    from converter.template.report import format_report, template_report

    report = template_report(build_template(args.template))
    if args.json:
        _print_json(report)
    else:
        print(format_report(report))
    return 0


def cmd_demo(args: argparse.Namespace) -> int:
    from pathlib import Path

    from converter.mjcf.export import write_model_folder
    from converter.sim.cli import print_summary, run_scenario
    from converter.template import build_template
    from converter.template.report import format_report, template_report

    t0 = time.perf_counter()
    print(format_report(template_report(build_template("frank"))))
    print(f"\nBuilt the FRANK template in {time.perf_counter() - t0:.1f} s.\n")
    out = Path(args.out)
    model = write_model_folder(build_template("jaw_hyoid_tongue"), out / "jaw_hyoid_tongue")
    print(f"Exported the jaw-hyoid-tongue model to {model}/ (open scene.xml in MuJoCo's viewer).")
    scenario = Path(__file__).resolve().parents[1] / "scenarios" / "vowel_a.toml"
    result = run_scenario(scenario, model, out / "vowel_a")
    print_summary(result, out / "vowel_a")
    return 0 if result["stable"] else 1


def cmd_data_check(args: argparse.Namespace) -> int:
    from converter.data import fetch, registry
    from converter.versions import check_versions

    paths = sorted(registry())
    for p in paths:
        fetch(p)
    print(f"{len(paths)} ArtiSynth files present and verified")
    problems = [r.problem() for r in check_versions() if r.problem()]
    for line in problems:
        print(f"frankmj: warning: {line}", file=sys.stderr)
    print(f"dependencies: {'as tested' if not problems else f'{len(problems)} differ from the tested set'} "
          "(frankmj doctor lists them)")
    return 0


def cmd_doctor(args: argparse.Namespace) -> int:
    from converter.data import ENV_VAR
    from converter.versions import check_versions, report

    rows = check_versions()
    print(report(rows))
    local = os.environ.get(ENV_VAR)
    print(f"{ENV_VAR}: {local or 'not set (files are downloaded from the pinned commit)'}"
          + ("" if not local or os.path.isdir(local) else "  WARNING: not a directory"))
    print(f"MUJOCO_GL: {os.environ.get('MUJOCO_GL')}")
    return 0 if all(r.in_range for r in rows) else 1


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="frankmj", description=DESCRIPTION,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--version", action="version", version=f"frankmj {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    p = sub.add_parser("demo", help="start here: template report, export a model, simulate the vowel /a/")
    p.add_argument("--out", default="frankmj-demo", help="output folder (default ./frankmj-demo)")
    p.set_defaults(func=cmd_demo)

    p = sub.add_parser("template", help="inspect the FRANK template")
    tsub = p.add_subparsers(dest="template_command", metavar="ACTION")
    r = tsub.add_parser("report", help="mesh quality, masses, muscle and attachment counts")
    r.add_argument("--template", default="frank", help="template preset: frank, jaw_hyoid_tongue, jaw_hyoid (default frank)")
    r.add_argument("--json", action="store_true", help="print one JSON object instead of text")
    r.set_defaults(func=cmd_template_report)

    p = sub.add_parser("data", help="the ArtiSynth library files frankmj uses")
    dsub = p.add_subparsers(dest="data_command", metavar="ACTION")
    c = dsub.add_parser("check", help="fetch (or find locally) and hash-check every registered file")
    c.set_defaults(func=cmd_data_check)

    p = sub.add_parser("doctor", help="versions in use against the declared ranges and the tested set")
    p.set_defaults(func=cmd_doctor)

    _add_optional_commands(sub)
    return parser


def _add_optional_commands(sub: argparse._SubParsersAction) -> None:
    """Subcommands contributed by other subpackages (each module exposes ``add_commands``)."""
    import importlib

    for module in ("converter.mjcf.cli", "converter.sim.cli", "converter.inverse.cli", "converter.envs.cli",
                   "converter.registration.cli", "converter.subject.cli"):
        try:
            mod = importlib.import_module(module)
        except ModuleNotFoundError as exc:
            if exc.name and module.startswith(exc.name):
                continue  # subpackage not present in this build
            raise
        mod.add_commands(sub)


#: The two warnings MuJoCo 4.0.1 raises on most steps of a flex model under ``integrator="discrete"``
#: when its block-preconditioned M + K solve (which only seeds the Newton solve) hits the iteration
#: cap; the second is the first reported as a singular inertia.
_FLEX_PRECONDITIONER_WARNINGS = ("Flex stiffness is too ill-conditioned",
                                 "Inertia matrix is too close to singular, or the effective-metric solve")


def _quiet_mujoco_warnings() -> None:
    """Print each kind of MuJoCo warning once, on one line (run summaries count them all).

    MuJoCo's discrete integrator reports the ill-conditioned flex preconditioner on most steps of
    soft-tissue models; it changes cost, not results (measured: see the flex notes), so repeating it
    would drown the output.
    """
    import mujoco

    seen: set[str] = set()

    def handler(message: str) -> None:
        text = message.strip()
        if text.startswith(_FLEX_PRECONDITIONER_WARNINGS):
            key = "flex preconditioner"
            line = ("frankmj: MuJoCo reports that the M+K solve seeding its Newton solve stopped "
                    "under-converged (its 'ill-conditioned flex stiffness' and 'inertia close to "
                    "singular' warnings). Expected for soft-tissue models and harmless: the Newton "
                    "solve still converges (README, Speed). Shown once.")
        else:
            key = text.split(":")[0][:60]
            line = f"frankmj: MuJoCo warning (shown once): {text.split('. ')[0]}"
        if key not in seen:
            seen.add(key)
            print(line, file=sys.stderr)

    mujoco.set_mju_user_warning(handler)


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not hasattr(args, "func"):
        parser.print_help()
        return 1
    _quiet_mujoco_warnings()
    from converter.versions import mujoco_warning

    if (warning := mujoco_warning()) is not None:
        print(warning, file=sys.stderr)
    try:
        return int(args.func(args) or 0)
    except FrankmjError as exc:
        print(f"frankmj: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("frankmj: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
