"""Access to the ArtiSynth model library files that the FRANK template is built from.

The files are never shipped with frankmj. They are read either

* from a local directory laid out like the ``artisynth/artisynth_models`` repository, named by the
  environment variable ``FRANKMJ_ARTISYNTH_DIR`` (nothing is downloaded then), or
* downloaded once with :mod:`pooch` from the repository at the pinned commit :data:`COMMIT`
  into the user cache.

Either way every file is checked against the sha256 in the package's ``registry.txt``.

Paths are given relative to the repository root (``src/artisynth/models/...``) or, as a shortcut,
relative to ``src/artisynth/models/`` (``"jawTongue/geometry/ubcmarkers.txt"``).
"""

from __future__ import annotations

import hashlib
import os
from dataclasses import dataclass
from functools import lru_cache
from importlib import resources
from pathlib import Path

from converter.errors import DataError

COMMIT = "bcda205032fb338e6bf00f3b81e60e9a0826641a"
"""The pinned commit of ``artisynth/artisynth_models``."""

ENV_VAR = "FRANKMJ_ARTISYNTH_DIR"
"""Environment variable naming a local copy of the library (no download when set)."""

BASE_URL = f"https://raw.githubusercontent.com/artisynth/artisynth_models/{COMMIT}/"
MODELS_PREFIX = "src/artisynth/models/"


@dataclass(frozen=True)
class RegistryEntry:
    """One library file: its repository path, sha256 and size in bytes."""

    path: str
    sha256: str
    size: int


@lru_cache(maxsize=1)
def registry() -> dict[str, RegistryEntry]:
    """The files frankmj may use, keyed by repository path (from the package's ``registry.txt``)."""
    text = resources.files("converter").joinpath("registry.txt").read_text(encoding="utf-8")
    out: dict[str, RegistryEntry] = {}
    for line in text.splitlines():
        if not line.strip() or line.startswith("#"):
            continue
        path, sha, size = line.split("\t")
        out[path] = RegistryEntry(path, sha, int(size))
    return out


def normalise(path: str) -> str:
    """Return the repository path for ``path`` (accepts the ``src/artisynth/models/`` shortcut)."""
    path = path.lstrip("/")
    return path if path.startswith("src/") else MODELS_PREFIX + path


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


@lru_cache(maxsize=None)
def _verified(path: Path, mtime_ns: int, size: int, expected: str) -> bool:
    return _sha256(path) == expected


def local_root() -> Path | None:
    """The local library copy named by :data:`ENV_VAR`, or ``None`` when it is unset."""
    value = os.environ.get(ENV_VAR)
    if not value:
        return None
    root = Path(value).expanduser()
    if not root.is_dir():
        raise DataError(f"{ENV_VAR}={value} is not a directory; point it at a copy of artisynth_models")
    return root.resolve()


def fetch(path: str) -> Path:
    """Return a local, hash-verified path of one library file.

    Raises :class:`DataError` if the file is not in the registry, is missing from the local copy,
    fails its hash check, or cannot be downloaded.
    """
    key = normalise(path)
    entry = registry().get(key)
    if entry is None:
        raise DataError(f"{key} is not in frankmj's registry of ArtiSynth files")
    root = local_root()
    if root is not None:
        local = root / key
        if not local.is_file():
            raise DataError(f"{local} is missing from {ENV_VAR}={root}")
        st = local.stat()
        if st.st_size != entry.size or not _verified(local, st.st_mtime_ns, st.st_size, entry.sha256):
            raise DataError(f"{local} does not match its sha256 in the registry (pinned commit {COMMIT[:7]})")
        return local
    return _download(entry)


def library_folders() -> list[Path]:
    """The folders frankmj reads the library from (the local copy, a ``FRANKMJ_CACHE``): never outputs."""
    value = os.environ.get(ENV_VAR)
    folders = [Path(value).expanduser()] if value else []
    if os.environ.get("FRANKMJ_CACHE"):
        folders.append(Path(os.environ["FRANKMJ_CACHE"]).expanduser())
    return folders


def _download(entry: RegistryEntry) -> Path:
    import pooch  # imported lazily: only needed when no local copy is configured

    pooch.get_logger().setLevel("WARNING")  # no per-file chatter; errors are reported below
    cache = Path(os.environ.get("FRANKMJ_CACHE", pooch.os_cache("frankmj"))) / COMMIT[:12]
    fetcher = pooch.create(
        path=cache,
        base_url=BASE_URL,
        registry={e.path: f"sha256:{e.sha256}" for e in registry().values()},
    )
    try:
        return Path(fetcher.fetch(entry.path, progressbar=False))
    except Exception as exc:  # network errors come in many types (requests, socket, OSError)
        raise DataError(
            f"cannot download {entry.path} from artisynth/artisynth_models@{COMMIT[:7]} "
            f"({type(exc).__name__}); offline? set {ENV_VAR} to a local copy of the library"
        ) from None
