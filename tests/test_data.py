"""Data access: local copy with hash checks, clear errors offline, and no library data in the repo."""

from __future__ import annotations

import hashlib
import subprocess
from pathlib import Path

import pytest

from converter import data
from converter.errors import DataError

REPO = Path(__file__).resolve().parents[1]


def test_registry_pins_commit_and_hashes():
    reg = data.registry()
    assert len(reg) > 100
    entry = reg["src/artisynth/models/tongue3d/geometry/tongue.node"]
    assert len(entry.sha256) == 64 and entry.size > 0
    assert data.COMMIT == "bcda205032fb338e6bf00f3b81e60e9a0826641a"


def test_fetch_local_copy_is_verified():
    path = data.fetch("tongue3d/geometry/tongue.node")
    assert path.is_file()
    assert hashlib.sha256(path.read_bytes()).hexdigest() == data.registry()[data.normalise("tongue3d/geometry/tongue.node")].sha256


def test_tampered_local_file_is_rejected(tmp_path, monkeypatch):
    rel = data.normalise("jawTongue/geometry/ubcmarkers.txt")
    src = data.fetch(rel).read_bytes()
    target = tmp_path / rel
    target.parent.mkdir(parents=True)
    target.write_bytes(src.replace(b"0", b"1", 1))
    monkeypatch.setenv(data.ENV_VAR, str(tmp_path))
    with pytest.raises(DataError, match="sha256"):
        data.fetch(rel)


def test_missing_file_and_bad_dir(tmp_path, monkeypatch):
    monkeypatch.setenv(data.ENV_VAR, str(tmp_path))
    with pytest.raises(DataError, match="missing"):
        data.fetch("jawTongue/geometry/ubcmarkers.txt")
    monkeypatch.setenv(data.ENV_VAR, str(tmp_path / "nope"))
    with pytest.raises(DataError, match="not a directory"):
        data.fetch("jawTongue/geometry/ubcmarkers.txt")


def test_unregistered_file():
    with pytest.raises(DataError, match="not in frankmj's registry"):
        data.fetch("jawTongue/geometry/does_not_exist.obj")


def test_offline_without_variable_says_what_to_set(tmp_path, monkeypatch):
    monkeypatch.delenv(data.ENV_VAR, raising=False)
    monkeypatch.setenv("FRANKMJ_CACHE", str(tmp_path))
    monkeypatch.setattr(data, "BASE_URL", "http://127.0.0.1:9/")  # nothing listens: offline
    with pytest.raises(DataError) as err:
        data.fetch("jawTongue/geometry/ubcmarkers.txt")
    msg = str(err.value)
    assert data.ENV_VAR in msg and "\n" not in msg


def test_cli_offline_prints_one_line(tmp_path):
    env = {"PATH": "/usr/bin:/bin", "FRANKMJ_CACHE": str(tmp_path), "HOME": str(tmp_path),
           "FRANKMJ_BASE_URL_FOR_TESTS": "http://127.0.0.1:9/"}
    import sys

    proc = subprocess.run([sys.executable, "-c",
                           "import converter.data as d; d.BASE_URL='http://127.0.0.1:9/';"
                           "from converter.cli import main; raise SystemExit(main(['template','report','--template','jaw_hyoid']))"],
                          capture_output=True, text=True, env=env, timeout=120)
    assert proc.returncode == 2
    lines = [l for l in proc.stderr.splitlines() if l.strip()]
    assert len(lines) == 1 and lines[0].startswith("frankmj: error:") and data.ENV_VAR in lines[0]


def test_no_library_file_is_tracked():
    known = {e.sha256 for e in data.registry().values()}
    files = subprocess.run(["git", "ls-files", "-z"], cwd=REPO, capture_output=True, text=True).stdout.split("\0")
    hits = [f for f in files if f and (REPO / f).is_file()
            and hashlib.sha256((REPO / f).read_bytes()).hexdigest() in known]
    assert hits == []
