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
    """Seconds spent, keyed by ``(stage, level, component)``; level -1 where levels do not apply."""

    seconds: dict[tuple[str, int, str], float] = field(default_factory=dict)

    @contextmanager
    def measure(self, stage: str, level: int, component: str) -> Iterator[None]:
        t0 = time.perf_counter()
        try:
            yield
        finally:
            key = (stage, level, component)
            self.seconds[key] = self.seconds.get(key, 0.0) + time.perf_counter() - t0

    def merge(self, other: "Timings") -> None:
        for k, v in other.seconds.items():
            self.seconds[k] = self.seconds.get(k, 0.0) + v

    def total(self, stage: str | None = None) -> float:
        return sum(v for (s, _, _), v in self.seconds.items() if stage is None or s == stage)

    def rows(self) -> list[dict[str, object]]:
        """One dict per key, sorted by stage, level, component."""
        return [
            {"stage": s, "level": lv, "component": c, "seconds": v}
            for (s, lv, c), v in sorted(self.seconds.items(), key=lambda kv: (kv[0][0], kv[0][1], kv[0][2]))
        ]
