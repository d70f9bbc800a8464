"""Fixtures of the output-folder safety tests: a jaw_hyoid model and a synthetic subject (built once
per session, copied into each test's tmp folder), a 0.05 s scenario, a tree digest and ``refused``.

``refused(argv)`` runs ``converter.cli.main(argv)`` from ``tmp_path/work`` and asserts what every bad
input must give: exit status 2, exactly one stderr line ``frankmj: error: ...``, no traceback, and the
whole tmp tree (inputs, outputs, the current directory) unchanged, byte for byte.
"""

from __future__ import annotations

import hashlib
import os
import shutil
from dataclasses import dataclass
from pathlib import Path

import pytest

SCENARIO = """
[scenario]
name = "jh_short"
template = "jaw_hyoid"
[protocol]
settle = 0.02
ramp_end = 0.04
end = 0.05
[activations]
bi_ad = 0.1
"""


def tree_digest(root: Path) -> dict[str, str]:
    """Every entry below ``root``: files by sha256 and mode, folders and links by kind, mode or target."""
    out: dict[str, str] = {}
    for base, dirs, files in os.walk(root):
        for name in dirs + files:
            p = Path(base) / name
            rel = p.relative_to(root).as_posix()
            st = p.lstat()
            if p.is_symlink():
                out[rel] = f"link {os.readlink(p)}"
            elif p.is_dir():
                out[rel] = f"dir {st.st_mode:o}"
            else:
                out[rel] = f"file {st.st_mode:o} {hashlib.sha256(p.read_bytes()).hexdigest()}"
    return out


@pytest.fixture(scope="session")
def jh_model_master(tmp_path_factory) -> Path:
    from converter.mjcf.export import write_model_folder
    from converter.template import build_template

    return write_model_folder(build_template("jaw_hyoid"), tmp_path_factory.mktemp("cli_jh") / "model")


@pytest.fixture(scope="session")
def subject_master(tmp_path_factory) -> Path:
    """A synthetic subject (hyoid only, fast settings): its folder holds subject.toml and the meshes."""
    if not os.environ.get("FRANKMJ_ARTISYNTH_DIR"):
        pytest.skip("FRANKMJ_ARTISYNTH_DIR not set")
    from converter.subject.parts import template_parts
    from converter.subject.synthetic import make_synthetic_subject
    from converter.template import build_template

    parts = template_parts(build_template("jaw_hyoid"))
    syn = make_synthetic_subject(parts, tmp_path_factory.mktemp("cli_subj") / "subj", organs=("hyoid",), seed=5,
                                 amplitude=0.001, rotation_deg=10.0)
    return syn.toml.parent


@dataclass
class Place:
    """A test's tmp tree: ``root`` (hashed), ``work`` (the current directory), ``model``, ``scenario``."""

    root: Path
    work: Path
    model: Path
    scenario: Path

    def subject(self, master: Path) -> Path:
        """A copy of the synthetic subject folder under ``root``; returns its subject.toml."""
        dst = self.root / "subj"
        if not dst.exists():
            shutil.copytree(master, dst)
        return dst / "subject.toml"


@pytest.fixture
def place(tmp_path, jh_model_master, monkeypatch) -> Place:
    work = tmp_path / "work"
    work.mkdir()
    model = tmp_path / "model"
    shutil.copytree(jh_model_master, model)
    scenario = tmp_path / "inputs" / "jh.toml"
    scenario.parent.mkdir()
    scenario.write_text(SCENARIO)
    monkeypatch.chdir(work)
    return Place(tmp_path, work, model, scenario)


@pytest.fixture
def refused(place, capsys):
    from converter.cli import main

    def check(argv: list[str]) -> str:
        capsys.readouterr()
        before = tree_digest(place.root)
        rc = main([str(a) for a in argv])
        err = capsys.readouterr().err
        lines = err.strip().splitlines()
        assert rc == 2, err
        assert "Traceback" not in err
        assert len(lines) == 1 and lines[0].startswith("frankmj: error: "), err
        assert tree_digest(place.root) == before, "the command changed the file system"
        return lines[0]

    return check
