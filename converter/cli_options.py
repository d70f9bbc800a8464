"""Command-line options several ``frankmj`` commands share (``--out``/``--force``, ``--timestep``,
``--any-template``), so that no command's module imports another's."""

from __future__ import annotations

import argparse


def add_out_options(p: argparse.ArgumentParser, required: bool = True, default: str | None = None) -> None:
    """The shared ``--out DIR`` and ``--force`` options (the rules: :mod:`converter.outdir`)."""
    p.add_argument("--out", required=required, default=default, metavar="DIR",
                   help="output folder: created, or replaced atomically if it holds this command's own unchanged "
                        "output; any other non-empty folder is refused" + (f" (default {default})" if default else ""))
    p.add_argument("--force", action="store_true",
                   help="use --out even if it holds other files: the old folder is first renamed, untouched, to "
                        "DIR.backup-<time> beside it (never the current directory or a folder holding an input)")


def add_timestep_option(p: argparse.ArgumentParser, what: str) -> None:
    """The shared ``--timestep S`` option (seconds; checked by :func:`converter.mjcf.writer.check_timestep`)."""
    p.add_argument("--timestep", type=float, metavar="S",
                   help=f"{what} time step in seconds (default the model's, 0.005); larger is faster and less "
                        "accurate: README, Speed")


def add_any_template_option(p: argparse.ArgumentParser) -> None:
    """``--any-template``: run a scenario on a model folder of another template than it names."""
    p.add_argument("--any-template", action="store_true",
                   help="run the scenario even if --model is a model of another template than its [scenario] template")
