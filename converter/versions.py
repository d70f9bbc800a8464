"""The versions frankmj runs with, against what it declares and what CI tested.

frankmj declares ranges in ``pyproject.toml`` (an upper bound where a release has broken it, e.g.
``mujoco>=4.1,<4.2``: MuJoCo 4.1 changed tendon semantics and the constraint API) and keeps the
exact set CI passed in ``constraints.txt`` at the repository root (the README's install command
uses it). :func:`check_versions` compares the installed distributions with both, for
``frankmj doctor`` and for the one-line warning the command line prints when MuJoCo is outside
its declared range.
"""

from __future__ import annotations

import platform
import sys
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path

from packaging.requirements import Requirement
from packaging.utils import canonicalize_name
from packaging.version import InvalidVersion, Version

DISTRIBUTION = "frankmj"
CONSTRAINTS = Path(__file__).resolve().parents[1] / "constraints.txt"
"""The tested set, present in a source checkout (the README's editable install)."""


@dataclass(frozen=True)
class PackageStatus:
    """One declared dependency: installed version (None if missing), declared range, tested version."""

    name: str
    installed: str | None
    declared: str
    tested: str | None

    @property
    def in_range(self) -> bool:
        if self.installed is None:
            return False
        try:
            return Requirement(f"{self.name}{self.declared}").specifier.contains(Version(self.installed),
                                                                                prereleases=True)
        except InvalidVersion:
            return False

    @property
    def as_tested(self) -> bool | None:
        """Whether the installed version is the tested one (None when no tested set is known)."""
        if self.tested is None:
            return None
        return self.installed is not None and Version(self.installed) == Version(self.tested)

    def problem(self) -> str | None:
        """A one-line description of what is wrong, or None."""
        if self.installed is None:
            return f"{self.name} is not installed (frankmj needs {self.name}{self.declared})"
        if not self.in_range:
            return f"{self.name} {self.installed} is outside the declared range {self.declared or 'any'}"
        if self.as_tested is False:
            return f"{self.name} {self.installed} is not the tested {self.tested}"
        return None


def declared_requirements(extras: tuple[str, ...] = ()) -> list[Requirement]:
    """frankmj's installed requirements (those of ``extras`` too)."""
    out = []
    for text in metadata.requires(DISTRIBUTION) or []:
        req = Requirement(text)
        if req.marker is None or any(req.marker.evaluate({"extra": e}) for e in extras):
            out.append(req)
    return out


def tested_versions(path: Path = CONSTRAINTS) -> dict[str, str]:
    """``name -> version`` pinned in the constraints file (empty if it is not there)."""
    if not path.is_file():
        return {}
    pins: dict[str, str] = {}
    for line in path.read_text(encoding="utf-8").splitlines():
        line = line.split("#", 1)[0].strip()
        if "==" in line:
            name, version = line.split("==", 1)
            pins[canonicalize_name(name)] = version.split(";")[0].strip()
    return pins


def check_versions(extras: tuple[str, ...] = ("test",), constraints: Path = CONSTRAINTS,
                   names: tuple[str, ...] | None = None) -> list[PackageStatus]:
    """The status of every declared dependency (sorted by name), or of those in ``names`` only."""
    tested = tested_versions(constraints)
    rows = []
    for req in declared_requirements(extras):
        name = canonicalize_name(req.name)
        if names is not None and name not in names:
            continue
        try:
            installed: str | None = metadata.version(req.name)
        except metadata.PackageNotFoundError:
            installed = None
        rows.append(PackageStatus(name, installed, str(req.specifier), tested.get(name)))
    return sorted(rows, key=lambda r: r.name)


def mujoco_warning() -> str | None:
    """A warning line if the MuJoCo in use is outside frankmj's declared range, else None (run at
    every command's start, so it looks MuJoCo up alone)."""
    for row in check_versions(extras=(), names=("mujoco",)):
        if not row.in_range:
            return (f"frankmj: warning: {row.problem()}; results may differ from the tested set "
                    f"(pip install -e . -c constraints.txt)")
    return None


def report(rows: list[PackageStatus]) -> str:
    """The table ``frankmj doctor`` prints."""
    lines = [f"frankmj {metadata.version(DISTRIBUTION)} on Python {platform.python_version()} "
             f"({sys.platform}, {platform.machine()})",
             f"tested set: {CONSTRAINTS if CONSTRAINTS.is_file() else 'not found (not a source checkout)'}",
             f"{'package':<16} {'installed':<14} {'declared':<14} {'tested':<12} status"]
    for r in rows:
        status = r.problem() or "ok"
        lines.append(f"{r.name:<16} {r.installed or '-':<14} {r.declared or 'any':<14} {r.tested or '-':<12} "
                     f"{'ok' if status == 'ok' else 'WARNING: ' + status}")
    return "\n".join(lines)
