"""The declarative schema helper (converter.schema) on its own."""

from __future__ import annotations

from pathlib import Path

import pytest

from converter.errors import InputError
from converter.schema import Either, FilePath, Flag, Matrix, Names, Number, Table, TableArray, Text, validate

SCHEMA = Table({
    "allow_outside": Flag(default=False),
    "run": Table({
        "steps": Number(1, 100, integer=True, default=10),
        "gain": Number(0.0, 2.0, open_lo=True),
        "mode": Text(choices=("fast", "slow"), default="fast"),
        "parts": Names(choices=("jaw", "hyoid")),
        "limit": Either((Number(0.0, 1.0), Text(choices=("auto",)))),
        "grid": Matrix(2, 2),
    }, required=("gain",)),
    "files": Table({"mesh": FilePath(suffixes=(".obj",)), "out": FilePath(must_exist=False)}),
    "items": TableArray(Table({"name": Text()}, required=("name",))),
}, outside_key="allow_outside")


def check(data: dict, tmp_path: Path) -> dict:
    return validate(data, SCHEMA, tmp_path / "in" / "file.toml")


def error(data: dict, tmp_path: Path) -> str:
    with pytest.raises(InputError) as exc:
        check(data, tmp_path)
    msg = str(exc.value)
    assert "\n" not in msg and msg.startswith(str(tmp_path / "in" / "file.toml") + ": ")
    return msg.split(": ", 1)[1]


def test_defaults_and_conversions(tmp_path):
    out = check({"run": {"gain": 1, "limit": "auto", "grid": [[1, 2], [3, 4.5]]}}, tmp_path)
    assert out == {"allow_outside": False, "run": {"steps": 10, "mode": "fast", "gain": 1.0, "limit": "auto",
                                                   "grid": [[1.0, 2.0], [3.0, 4.5]]}}
    assert isinstance(out["run"]["gain"], float)


@pytest.mark.parametrize("data, message", [
    ({"rnu": {}}, "unknown table [rnu] (did you mean [run]?)"),
    ({"run": {"gain": 1, "stesp": 3}}, "unknown key 'stesp' in [run] (did you mean 'steps'?)"),
    ({"run": {"gain": 1, "nested": {"a": 1}}}, "unknown table [run.nested]"),
    ({"allow": True}, "unknown key 'allow' at the top of the file (did you mean 'allow_outside'?)"),
    ({"run": {}}, "[run]: missing required key 'gain'"),
    ({"run": {"gain": 0}}, "[run] gain = 0: out of range (0, 2]"),
    ({"run": {"gain": True}}, "[run] gain = true: must be a number in (0, 2]"),
    ({"run": {"gain": float("inf")}}, "[run] gain = inf: must be finite"),
    ({"run": {"gain": 1, "steps": 2.5}}, "[run] steps = 2.5: must be an integer in [1, 100]"),
    ({"run": {"gain": 1, "mode": "slwo"}}, "[run] mode = \"slwo\": must be one of \"fast\", \"slow\" (did you mean 'slow'?)"),
    ({"run": {"gain": 1, "parts": ["jaw", "jaw"]}}, "lists jaw twice"),
    ({"run": {"gain": 1, "parts": ["jow"]}}, "unknown name 'jow' (did you mean 'jaw'?)"),
    ({"run": {"gain": 1, "limit": 2}}, "[run] limit = 2: out of range [0, 1]"),
    ({"run": {"gain": 1, "limit": "a"}}, "[run] limit = \"a\": must be one of \"auto\""),
    ({"run": {"gain": 1, "limit": [1]}}, "[run] limit = [1]: must be a number in [0, 1] or one of \"auto\""),
    ({"run": {"gain": 1, "grid": [[1, 2]]}}, "must be a 2x2 array of numbers"),
    ({"run": 3}, "run = 3: must be a table"),
    ({"items": []}, "items = []: must be an array of at least 1 table(s)"),
    ({"items": [{"name": "a"}, {}]}, "[items.1]: missing required key 'name'"),
    ({'we"ird\nkey': {}}, 'unknown table ["we\\"ird\\nkey"]'),
])
def test_errors_name_the_key_and_the_value(tmp_path, data, message):
    assert error(data, tmp_path) == message or message in error(data, tmp_path)


def test_paths_are_resolved_and_confined(tmp_path):
    (tmp_path / "in").mkdir()
    (tmp_path / "in" / "m.obj").write_text("v 0 0 0\n")
    (tmp_path / "x.obj").write_text("v 0 0 0\n")
    (tmp_path / "in" / "sub").mkdir()
    (tmp_path / "in" / "sub" / "up.obj").symlink_to("../../x.obj")
    assert check({"files": {"mesh": "m.obj"}}, tmp_path)["files"]["mesh"] == (tmp_path / "in" / "m.obj").resolve()
    assert check({"files": {"mesh": "sub/../m.obj"}}, tmp_path)["files"]["mesh"] == (tmp_path / "in" / "m.obj").resolve()
    for value in ("../x.obj", str(tmp_path / "x.obj"), "sub/up.obj"):
        msg = error({"files": {"mesh": value}}, tmp_path)
        assert msg.startswith(f'[files] mesh = "{value}": resolves to {(tmp_path / "x.obj").resolve()}, outside') and \
            "allow_outside = true" in msg
    assert check({"allow_outside": True, "files": {"mesh": "sub/up.obj"}}, tmp_path)["files"]["mesh"] == (tmp_path / "x.obj").resolve()
    assert "must name a .obj file" in error({"files": {"mesh": "m.stl"}}, tmp_path)
    assert "not found" in error({"files": {"mesh": "gone.obj"}}, tmp_path)
    assert check({"files": {"out": "later.csv"}}, tmp_path)["files"]["out"] == (tmp_path / "in" / "later.csv").resolve()
    assert "must be true or false" in error({"allow_outside": 1}, tmp_path)
