"""Progress on stderr for the long commands: tqdm bars and coarse stage lines.

The command line decides whether to show them (:func:`wanted`: not with ``--json``, not when stderr
is not a terminal) and hands the library a callback; library functions are quiet by default.
"""

from __future__ import annotations

import sys
from collections.abc import Callable


def wanted(json_output: bool = False) -> bool:
    """Whether a command shows progress: never with ``--json``, and only when stderr is a terminal."""
    return not json_output and sys.stderr.isatty()


def stage_printer(enabled: bool) -> Callable[[str], None]:
    """``say(message)``: one ``frankmj: message`` line on stderr per stage (nothing when disabled)."""

    def say(message: str) -> None:
        if enabled:
            print(f"frankmj: {message}", file=sys.stderr, flush=True)

    return say


def time_bar(total_s: float, desc: str, enabled: bool) -> tuple[Callable[[float], None], Callable[[], None]]:
    """A bar over simulated time: ``update(t)`` with the time reached (s), and ``close()``."""
    from tqdm import tqdm

    bar = tqdm(total=round(total_s, 6), desc=desc, unit="s sim", disable=not enabled, leave=False, file=sys.stderr,
               bar_format="{l_bar}{bar}| {n:.3f}/{total:.3f} s sim [{elapsed}<{remaining}]")

    def update(t: float) -> None:
        bar.n = min(round(t, 6), bar.total)
        bar.refresh()

    return update, bar.close


def stage_bars(enabled: bool, unit: str = "it") -> tuple[Callable[[str, float, float | None], None], Callable[[], None]]:
    """One bar per stage, a stage at a time: ``progress(stage, done, total)`` (total None: a counter;
    a new stage name closes the previous bar), and ``close()``."""
    from tqdm import tqdm

    current: dict[str, tqdm] = {}

    def close() -> None:
        for b in current.values():
            b.close()
        current.clear()

    def progress(stage: str, done: float, total: float | None = None) -> None:
        bar = current.get(stage)
        if bar is None:
            close()
            bar = current[stage] = tqdm(total=total, desc=stage, unit=unit, disable=not enabled, leave=False,
                                        file=sys.stderr)
        if total is not None:
            bar.total = max(bar.total or 0, total)
        bar.n = round(done, 6)
        bar.refresh()

    return progress, close
