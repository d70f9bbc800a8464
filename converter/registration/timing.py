"""Wall-time accounting per stage, level and component of the registration, and progress hooks."""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field

ProgressFn = Callable[[str, int, int], None]
"""Progress callback ``(stage, done, total)``; ``total`` may be an upper bound."""


def no_progress(stage: str, done: int, total: int) -> None:
    """The default progress callback: does nothing."""


@dataclass
class Timings:
    """Seconds spent, keyed by ``(stage, level, component)``; level -1 where levels do not apply.

    ``seconds`` is wall time; ``cpu_seconds`` the process CPU time over the same spans (all
    threads), which is the better measure on a machine shared with other jobs.
    """

    seconds: dict[tuple[str, int, str], float] = field(default_factory=dict)
    cpu_seconds: dict[tuple[str, int, str], float] = field(default_factory=dict)

    @contextmanager
    def measure(self, stage: str, level: int, component: str) -> Iterator[None]:
        t0, c0 = time.perf_counter(), time.process_time()
        try:
            yield
        finally:
            key = (stage, level, component)
            self.seconds[key] = self.seconds.get(key, 0.0) + time.perf_counter() - t0
            self.cpu_seconds[key] = self.cpu_seconds.get(key, 0.0) + time.process_time() - c0

    def merge(self, other: "Timings") -> None:
        for k, v in other.seconds.items():
            self.seconds[k] = self.seconds.get(k, 0.0) + v
        for k, v in other.cpu_seconds.items():
            self.cpu_seconds[k] = self.cpu_seconds.get(k, 0.0) + v

    def total(self, stage: str | None = None) -> float:
        return sum(v for (s, _, _), v in self.seconds.items() if stage is None or s == stage)

    def rows(self) -> list[dict[str, object]]:
        """One dict per key (stage, level, component, seconds, cpu_seconds), sorted by stage, level, component."""
        return [
            {"stage": s, "level": lv, "component": c, "seconds": v, "cpu_seconds": self.cpu_seconds.get((s, lv, c), 0.0)}
            for (s, lv, c), v in sorted(self.seconds.items(), key=lambda kv: (kv[0][0], kv[0][1], kv[0][2]))
        ]
