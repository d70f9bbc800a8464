"""Declared ranges, the tested set (constraints.txt) and what is installed."""

from __future__ import annotations

from importlib import metadata

import mujoco
from packaging.requirements import Requirement
from packaging.version import Version

from converter import versions
from converter.cli import main


def _declared(name: str) -> Requirement:
    return next(r for r in versions.declared_requirements(("test",)) if r.name == name)


def test_installed_mujoco_is_inside_the_declared_range():
    spec = _declared("mujoco").specifier
    assert Version(mujoco.__version__) in spec, f"mujoco {mujoco.__version__} outside {spec}"
    assert any(s.operator == "<" for s in spec), "mujoco needs an upper bound: minor releases have broken frankmj"


def test_the_tested_set_pins_every_dependency_inside_its_range():
    pins = versions.tested_versions()
    assert pins, "constraints.txt is missing from the checkout"
    for req in versions.declared_requirements(("test",)):
        name = versions.canonicalize_name(req.name)
        assert name in pins, f"constraints.txt does not pin {name}"
        assert Version(pins[name]) in req.specifier, f"{name}=={pins[name]} outside {req.specifier}"


def test_status_names_each_kind_of_problem(tmp_path):
    pins = tmp_path / "constraints.txt"
    pins.write_text("# header\nmujoco==4.1.0\nNumPy==1.0 ; python_version>'3'\n", encoding="utf-8")
    assert versions.tested_versions(pins) == {"mujoco": "4.1.0", "numpy": "1.0"}
    ok = versions.PackageStatus("mujoco", "4.1.0", "<4.2,>=4.1", "4.1.0")
    assert ok.problem() is None and ok.as_tested
    assert "outside the declared range" in versions.PackageStatus("mujoco", "4.2.0", "<4.2,>=4.1", "4.1.0").problem()
    assert "not the tested 4.1.0" in versions.PackageStatus("mujoco", "4.1.1", "<4.2,>=4.1", "4.1.0").problem()
    assert "not installed" in versions.PackageStatus("mujoco", None, "<4.2,>=4.1", None).problem()
    assert versions.PackageStatus("x", "1.0", ">=1", None).as_tested is None


def test_doctor_lists_the_versions_in_use(capsys):
    assert main(["doctor"]) == 0
    out = capsys.readouterr().out
    assert f"mujoco           {mujoco.__version__}" in out
    assert f"frankmj {metadata.version('frankmj')}" in out

