"""Output folders that never lose a user's data.

Every command that writes a folder (``export-mjcf``, ``build-subject``, ``simulate``, ``track``,
``rollout``, ``bench-registration``, ``demo``) writes it through :class:`OutputFolder`:

* **Checked before any work** (:class:`OutputFolder` construction writes nothing): the path is not a
  file, not under a file, not a symbolic link, and its nearest existing ancestor is a writable folder.
  It is never the current directory or one of its parents, the home directory or one of its
  parents, an input, or a folder holding an input (even with ``force``).
* **Only frankmj's own output is replaced.** A finished folder holds a marker, :data:`MARKER`, with the
  command, the frankmj version, the time and every file written (size and mtime). An existing
  non-empty folder is replaced only if it is an output of the same command that nobody has changed
  since (no file added, removed or modified); anything else is *foreign* and refused, unless
  ``force``: then the foreign folder is renamed, untouched, to the sibling
  ``NAME.backup-YYYYmmdd-HHMMSS`` and a warning names it. Nothing frankmj did not write is deleted.
* **Atomic.** Files are written into a staging folder beside the output (``.NAME.frankmj-staging-*``)
  and swapped in with renames at the end; the previous output (with its stale files) goes only once
  the new one is in place. On any error the staging folder and any parent folders created for it
  are removed and the old output is untouched.
* Caches frankmj itself keeps in a model folder (:data:`CACHE_DIRS`) do not count as added files.
* Permissions follow the umask (the staging folder is made with mode 0o777 & ~umask).

Errors are :class:`~converter.errors.InputError` (one line, ``frankmj: error: ...`` on the command line).
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import secrets
import shutil
import tempfile
import time
import tomllib
from collections.abc import Iterable, Iterator
from pathlib import Path

from converter import __version__
from converter.errors import InputError

MARKER = ".frankmj-output.json"
#: Caches frankmj keeps inside a model folder (e.g. the posture task's targets): not user data, so
#: they neither make a folder foreign nor survive its replacement.
CACHE_DIRS = ("envs_cache",)

log = logging.getLogger(__name__)

FileRecord = dict[str, list[int]]  # relative posix path -> [size, mtime_ns]; folders map to []


def _absolute(path: str | Path) -> Path:
    """``path`` made absolute with ``..`` resolved, without following a final symbolic link."""
    p = Path(os.path.abspath(Path(path).expanduser()))
    return p.parent.resolve() / p.name if p.name else p


def _is_within(path: Path, folder: Path) -> bool:
    """Whether ``path`` is ``folder`` or lies inside it."""
    return path == folder or folder in path.parents


def inventory(folder: Path) -> FileRecord:
    """Every entry below ``folder`` except the marker: files with [size, mtime_ns], folders with []."""
    record: FileRecord = {}
    for root, dirs, files in os.walk(folder):
        base = Path(root)
        if base == folder:
            dirs[:] = [d for d in dirs if d not in CACHE_DIRS]
        for name in dirs:
            record[(base / name).relative_to(folder).as_posix()] = []
        for name in files:
            p = base / name
            rel = p.relative_to(folder).as_posix()
            if rel != MARKER:
                st = p.lstat()
                record[rel] = [st.st_size, st.st_mtime_ns]
    return record


def read_marker(folder: Path) -> dict | None:
    """The marker of a frankmj output folder, or None when it has none (or an unreadable one)."""
    try:
        marker = json.loads((folder / MARKER).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return marker if isinstance(marker, dict) else None


def foreign_reason(folder: Path, command: str) -> str | None:
    """Why the existing non-empty ``folder`` is not an unchanged ``command`` output (None if it is)."""
    marker = read_marker(folder)
    if marker is None:
        return "it is not a frankmj output"
    if marker.get("command") != command:
        return f"it is the output of 'frankmj {marker.get('command')}', not of 'frankmj {command}'"
    recorded, present = marker.get("files", {}), inventory(folder)
    added = sorted(set(present) - set(recorded))
    if added:
        return f"files were added since frankmj wrote it ({', '.join(added[:3])}{', ...' if len(added) > 3 else ''})"
    changed = sorted(k for k, v in recorded.items() if present.get(k) != v)
    if changed:
        return f"files were changed or removed since frankmj wrote it ({', '.join(changed[:3])}{', ...' if len(changed) > 3 else ''})"
    return None


def toml_file_references(path: str | Path) -> list[Path]:
    """Existing files and folders that the string values of a TOML file name (relative to its folder).

    Used to protect a scenario's or subject's own files as inputs; an unreadable file gives []."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return []
    found: list[Path] = []

    def walk(value: object) -> None:
        if isinstance(value, dict):
            for v in value.values():
                walk(v)
        elif isinstance(value, list):
            for v in value:
                walk(v)
        elif isinstance(value, str) and value and len(value) < 4096:
            p = path.parent / value.split("#")[0]
            with contextlib.suppress(OSError, ValueError):
                if p.exists():
                    found.append(p)

    walk(data)
    return found


class OutputFolder:
    """An output folder of ``command``, checked on construction and written with :meth:`writing`.

    ``inputs``: files and folders the command reads (never replaced, nor any folder holding them).
    ``force``: replace a foreign folder too, after renaming it aside (module docstring).
    """

    def __init__(self, path: str | Path, command: str, *, inputs: Iterable[str | Path | None] = (),
                 force: bool = False, option: str = "--out") -> None:
        self.given = str(path)
        self.path = _absolute(path)
        self.command = command
        self.force = force
        self.option = option
        self.backup: Path | None = None
        self._staging: Path | None = None
        self._created: list[Path] = []
        from converter.data import library_folders

        self._check_place([_absolute(p) for p in [*inputs, *library_folders()] if p is not None])
        self._check_existing()

    # -- checks ------------------------------------------------------------------------------------
    def _error(self, message: str) -> InputError:
        return InputError(f"{self.option} {self.given}: {message}")

    def _check_place(self, inputs: list[Path]) -> None:
        out, home = self.path, Path("/")
        if out.is_symlink():
            raise self._error("is a symbolic link; give the folder it points to")
        if _is_within(Path.cwd().resolve(), out):
            raise self._error("is the current directory or one of its parents; give a new folder for the output")
        with contextlib.suppress(RuntimeError):  # (no home directory known)
            home = Path.home().resolve()
        if _is_within(home, out):
            raise self._error("is the home directory or one of its parents; give a new folder for the output")
        for p in inputs:
            for candidate in {p, p.resolve()}:
                if _is_within(candidate, out):
                    what = "is an input" if candidate == out else f"holds an input ({candidate})"
                    raise self._error(f"{what} of this command; give a separate output folder")
        if out.exists() and not out.is_dir():
            raise self._error("exists and is not a folder")
        ancestor = out.parent
        while not ancestor.exists():
            ancestor = ancestor.parent
        if not ancestor.is_dir():
            raise self._error(f"cannot be created: {ancestor} is a file, not a folder")
        if not os.access(ancestor, os.W_OK | os.X_OK):
            raise self._error(f"cannot be created: {ancestor} is not writable")
        try:  # os.access trusts root and ignores read-only or virtual file systems: try it
            os.rmdir(tempfile.mkdtemp(prefix=".frankmj-probe-", dir=ancestor))
        except OSError as exc:
            raise self._error(f"cannot be created in {ancestor} ({exc.strerror or exc})") from None

    def _check_existing(self) -> None:
        """Refuse an existing non-empty ``path`` that is foreign (unless ``force``)."""
        if not self.path.is_dir() or not any(self.path.iterdir()):
            return
        reason = foreign_reason(self.path, self.command)
        if reason is not None and not self.force:
            raise self._error(f"folder is not empty and {reason}; frankmj replaces only its own unchanged "
                              "output. Choose a new folder, or give --force to move this one aside first")

    # -- writing -----------------------------------------------------------------------------------
    @contextlib.contextmanager
    def writing(self) -> Iterator[Path]:
        """Yield an empty staging folder; on success it becomes :attr:`path`, on error it is removed."""
        staging = self.stage()
        try:
            yield staging
            self.commit()
        except BaseException:
            self.discard()
            raise

    def stage(self) -> Path:
        """Create the staging folder (and missing parents of the output) and return it."""
        missing = [p for p in [self.path.parent, *self.path.parent.parents] if not p.exists()]
        staging = self.path.with_name(f".{self.path.name}.frankmj-staging-{secrets.token_hex(4)}")
        try:
            for p in reversed(missing):
                p.mkdir()
                self._created.append(p)
            staging.mkdir(mode=0o777)  # the umask applies
        except OSError as exc:
            self.discard()
            raise self._error(f"cannot be created ({exc.strerror or exc})") from None
        self._staging = staging
        return staging

    def discard(self) -> None:
        """Remove the staging folder and the parent folders :meth:`stage` created."""
        if self._staging is not None:
            shutil.rmtree(self._staging, ignore_errors=True)
            self._staging = None
        for p in reversed(self._created):
            with contextlib.suppress(OSError):
                p.rmdir()
        self._created = []

    def commit(self) -> Path:
        """Write the marker into the staging folder and swap it in (module docstring)."""
        if self._staging is None:
            raise RuntimeError("commit() before stage()")
        staging, out = self._staging, self.path
        marker = {"command": self.command, "frankmj_version": __version__,
                  "written": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "files": inventory(staging)}
        (staging / MARKER).write_text(json.dumps(marker, indent=1), encoding="utf-8")
        if out.is_dir() and any(out.iterdir()):
            reason = foreign_reason(out, self.command)
            if reason is not None and not self.force:
                raise self._error(f"changed while frankmj was running ({reason}); left as it is")
            aside = self._backup_name() if reason is not None else out.with_name(f".{out.name}.frankmj-old-{secrets.token_hex(4)}")
            out.rename(aside)
            try:
                staging.rename(out)
            except OSError:
                aside.rename(out)
                raise
            if reason is None:
                shutil.rmtree(aside, ignore_errors=True)
            else:
                self.backup = aside
                log.warning("frankmj: warning: moved the existing %s aside to %s (%s)", out, aside, reason)
        else:
            if out.is_dir():
                out.rmdir()
            staging.rename(out)
        self._staging, self._created = None, []
        return out

    def _backup_name(self) -> Path:
        stamp = time.strftime("%Y%m%d-%H%M%S")
        candidate = self.path.with_name(f"{self.path.name}.backup-{stamp}")
        n = 2
        while candidate.exists():
            candidate = self.path.with_name(f"{self.path.name}.backup-{stamp}-{n}")
            n += 1
        return candidate

    def final(self, staged: str | Path) -> Path:
        """Where a path inside the staging folder will be once committed."""
        if self._staging is None:
            return Path(staged)
        return self.path / Path(staged).relative_to(self._staging)
