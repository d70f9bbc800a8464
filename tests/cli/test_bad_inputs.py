"""Bad inputs through the ``frankmj`` command line: exit status 2, exactly one line on stderr that
starts ``frankmj: error:`` and says what and where, no traceback, and the file system unchanged.

Scenarios run on the jaw_hyoid model folder (exported once per session); subject cases fail while
the subject is loaded, before any template is built.
"""

from __future__ import annotations

import hashlib
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest

from converter.cli import main

SCENARIO = """[scenario]
name = "jh_short"
template = "jaw_hyoid"
[protocol]
settle = 0.01
ramp_end = 0.03
end = 0.05
[activations]
bi_ad = 0.1
"""
TRACK = SCENARIO + """[targets]
source = "forward"
jaw = ["marker_lowerincisor", "marker_ltmj"]
[tracking]
bilateral = true
"""
CUBE_OBJ = "".join(f"v {x} {y} {z}\n" for x, y, z in
                   [(0, 0, 0), (50, 0, 0), (50, 50, 0), (0, 50, 0), (0, 0, 50), (50, 0, 50), (50, 50, 50), (0, 50, 50)]) + \
    "".join(f"f {a} {b} {c}\n" for a, b, c in [(1, 3, 2), (1, 4, 3), (5, 6, 7), (5, 7, 8), (1, 2, 6), (1, 6, 5), (2, 3, 7),
                                               (2, 7, 6), (3, 4, 8), (3, 8, 7), (4, 1, 5), (4, 5, 8)])
OUTSIDE = "outside the file's folder"


@dataclass(frozen=True)
class Case:
    """``command`` (simulate, track, build) on ``main`` (the file under test, in the folder ``in/``),
    the other ``files`` of the tree (relative to the test folder; ``->x``: a symlink to x), the
    words the error line must hold and ``extra`` arguments (``{in}``: the folder of ``main``)."""

    command: str
    main: str
    needles: tuple[str, ...]
    files: dict[str, str] = field(default_factory=dict)
    extra: tuple[str, ...] = ()


def scenario(change: str = "", base: str = SCENARIO) -> str:
    """The short scenario with ``old|new`` replacements (``;``-separated) or extra text appended."""
    text = base
    for part in filter(None, change.split(";")):
        if "|" in part:
            old, new = part.split("|")
            assert old in text, old
            text = text.replace(old, new)
        else:
            text += part.replace("\\n", "\n")
    return text


def subject(organ: str = '[organs.jaw]\nsurface = "jaw.obj"\n', head: str = "") -> str:
    return head + organ


JAW = {"in/jaw.obj": CUBE_OBJ}

CASES: dict[str, Case] = {
    # forward scenarios: misspelt tables and keys
    "activation_table": Case("simulate", scenario("[activations]|[activation]"),
                             ("scenario.toml: unknown table [activation] (did you mean [activations]?)",)),
    "protocol_table": Case("simulate", scenario("[protocol]|[protocl]"), ("unknown table [protocl] (did you mean [protocol]?)",)),
    "protocol_key": Case("simulate", scenario("settle = 0.01|setle = 0.01"), ("unknown key 'setle' in [protocol] (did you mean 'settle'?)",)),
    "scenario_key": Case("simulate", scenario('template = "jaw_hyoid"|templat = "jaw_hyoid"'),
                         ("unknown key 'templat' in [scenario] (did you mean 'template'?)",)),
    "top_level_key": Case("simulate", 'nme = "x"\n' + SCENARIO, ("unknown key 'nme' at the top of the file",)),
    "template_value": Case("simulate", scenario('"jaw_hyoid"|"jaw_hyod"'), ('template = "jaw_hyod"', "did you mean 'jaw_hyoid'")),
    "template_mismatch": Case("simulate", scenario('"jaw_hyoid"|"jaw_hyoid_tongue"'),
                              ('template = "jaw_hyoid_tongue" but the model', '"jaw_hyoid" template', "--any-template")),
    "activation_range": Case("simulate", scenario("bi_ad = 0.1|bi_ad = 1.5"), ("[activations] bi_ad = 1.5: out of range [0, 1]",)),
    "activation_type": Case("simulate", scenario('bi_ad = 0.1|bi_ad = "high"'), ('[activations] bi_ad = "high": must be a number',)),
    "activation_name": Case("simulate", scenario("bi_ad = 0.1|bi_adx = 0.1"), ("'bi_adx' is neither", "did you mean 'bi_ad'")),
    "protocol_nan": Case("simulate", scenario("end = 0.05|end = nan"), ("[protocol] end = nan: must be finite",)),
    "protocol_negative": Case("simulate", scenario("settle = 0.01|settle = -0.01"), ("[protocol] settle = -0.01: out of range [0, 600]",)),
    "protocol_milliseconds": Case("simulate", scenario("end = 0.05|end = 4000"), ("[protocol] end = 4000: out of range (0, 600]",)),
    "protocol_order": Case("simulate", scenario("settle = 0.01|settle = 0.04"), ("settle <= ramp_end <= end",)),
    "absent_type": Case("simulate", scenario('template = "jaw_hyoid"|absent = "SteH"'), ('absent = "SteH": must be a list of names',)),
    "not_toml": Case("simulate", "[scenario\n", ("not valid TOML",)),
    # inverse scenarios
    "tracking_table": Case("track", scenario("[tracking]|[trackng]", TRACK), ("unknown table [trackng] (did you mean [tracking]?)",)),
    "tracking_key": Case("track", scenario("\\nwn = 1\\n", TRACK), ("unknown key 'wn' in [tracking] (did you mean 'wm'?)",)),
    "tracking_range": Case("track", scenario("\\nposition_gain = 3\\n", TRACK), ("[tracking] position_gain = 3: out of range (0, 2]",)),
    "tracking_choice": Case("track", scenario('\\nderivative = "analytc"\\n', TRACK), ("did you mean 'analytic'",)),
    "tracking_type": Case("track", scenario("bilateral = true|bilateral = 1", TRACK), ("[tracking] bilateral = 1: must be true or false",)),
    "dorsum_range": Case("track", scenario('jaw = ["marker_lowerincisor", "marker_ltmj"]|jaw = { dorsum = 0 }', TRACK),
                         ("[targets.jaw] dorsum = 0: out of range [1, 10000]",)),
    "weights_range": Case("track", scenario("[tracking]|weights = { jaw = -1 }\n[tracking]", TRACK),
                          ("[targets.weights] jaw = -1: out of range",)),
    "targets_dotdot": Case("track", scenario('source = "forward"|targets = "../t.npz"', TRACK), ('targets = "../t.npz"', OUTSIDE),
                           {"t.npz": "x"}),
    "targets_absolute": Case("track", scenario('source = "forward"|targets = "/etc/passwd"', TRACK), ("resolves to /etc/passwd", OUTSIDE)),
    "targets_symlink": Case("track", scenario('source = "forward"|targets = "link.npz"', TRACK), ('targets = "link.npz"', OUTSIDE),
                            {"t.npz": "x", "in/link.npz": "->../t.npz"}),
    "targets_suffix": Case("track", scenario('source = "forward"|targets = "t.txt"', TRACK), ("must name a .npz file",), {"in/t.txt": "x"}),
    "targets_missing": Case("track", scenario('source = "forward"|targets = "gone.npz"', TRACK), ("gone.npz not found",)),
    # subject.toml
    "surface_etc_passwd": Case("build", subject('[organs.jaw]\nsurface = "/etc/passwd"\n'), ("resolves to /etc/passwd", OUTSIDE)),
    "surface_dotdot": Case("build", subject('[organs.jaw]\nsurface = "../../x.obj"\n'), ('[organs.jaw] surface = "../../x.obj"', OUTSIDE)),
    "surface_outside_valid": Case("build", subject('[organs.jaw]\nsurface = "../other/jaw.obj"\n'), (OUTSIDE, "allow_outside = true"),
                                  {"other/jaw.obj": CUBE_OBJ}),
    "surface_symlink": Case("build", subject(), ('surface = "jaw.obj": resolves to', OUTSIDE),
                            {"other/jaw.obj": CUBE_OBJ, "in/jaw.obj": "->../other/jaw.obj"}),
    "surface_suffix": Case("build", subject('[organs.jaw]\nsurface = "jaw.txt"\n'), ("must name a .obj, .stl, .ply, .vtk, .vtu file",),
                           {"in/jaw.txt": CUBE_OBJ}),
    "subject_table": Case("build", subject(head='[subjet]\nname = "x"\n'), ("unknown table [subjet] (did you mean [subject]?)",), JAW),
    "organ_key": Case("build", subject('[organs.jaw]\nsurfce = "jaw.obj"\n'), ("unknown key 'surfce' in [organs.jaw] (did you mean 'surface'?)",), JAW),
    "organ_name": Case("build", subject('[organs.jw]\nsurface = "jaw.obj"\n'), ("unknown organ 'jw' (did you mean 'jaw'?)",), JAW),
    "planned_organ": Case("build", subject('[organs.larynx]\nsurface = "jaw.obj"\n'), ("[organs.larynx]", "not modelled"), JAW),
    "units_value": Case("build", subject(head='[subject]\nunits = "furlong"\n'), ('[subject] units = "furlong": must be one of',), JAW),
    "geometry_value": Case("build", subject('[organs.jaw]\nsurface = "jaw.obj"\ngeometry = "partal"\n'), ("did you mean 'partial'",), JAW),
    "overlap_range": Case("build", subject('[organs.jaw]\nsurface = "jaw.obj"\ngeometry = "partial"\noverlap_mm = 100\n'),
                          ("[organs.jaw] overlap_mm = 100: out of range (0, 50] (mm)",), JAW),
    "label_without_labels": Case("build", subject('[organs.jaw]\nsurface = "jaw.obj"\nlabel = 3\n'), ("'label' applies to 'labels' only",), JAW),
    "allow_outside_type": Case("build", subject(head='allow_outside = "yes"\n'), ('allow_outside = "yes": must be true or false',), JAW),
    "settings_value": Case("build", subject(head='[registration]\nsettings = "fats"\n'), ("did you mean 'fast'",), JAW),
    "group_twice": Case("build", subject() + '[[registration.groups]]\nsource = ["jaw"]\n[[registration.groups]]\nname = "b"\nsource = ["jaw"]\n',
                        ("part 'jaw' is already deformed by group 'group0'",), JAW),
    "nan_vertex": Case("build", subject(), ("jaw.obj:3", "NaN vertex coordinate"), {"in/jaw.obj": CUBE_OBJ.replace("v 50 50 0", "v 50 nan 0")}),
    "degenerate_mesh": Case("build", subject(), ("jaw.obj", "every triangle is degenerate"), {"in/jaw.obj": "v 0 0 0\nv 1 0 0\nv 2 0 0\nf 1 2 3\n"}),
    "simulate_scenario_typo": Case("build", subject(), ("scenario.toml: unknown table [protocl]",),
                                   {**JAW, "in/scenario.toml": scenario("[protocol]|[protocl]")}, ("--simulate", "{in}/scenario.toml")),
    "garbage_stl": Case("build", subject('[organs.jaw]\nsurface = "jaw.stl"\n'), ("jaw.stl",), {"in/jaw.stl": "solid x\n\x00\x01 not a facet"}),
}


def tree_digest(*roots: Path) -> dict[str, str]:
    """Every path under ``roots`` -> sha256 of its content (links: their target; folders: 'dir')."""
    out = {}
    for root in roots:
        for dirpath, dirs, files in os.walk(root):
            for name in dirs + files:
                p = Path(dirpath) / name
                key = str(p)
                if p.is_symlink():
                    out[key] = "->" + os.readlink(p)
                elif p.is_dir():
                    out[key] = "dir"
                else:
                    out[key] = hashlib.sha256(p.read_bytes()).hexdigest()
    return out


def write_tree(root: Path, case: Case) -> Path:
    name = "scenario.toml" if case.command in ("simulate", "track") else "subject.toml"
    (root / "in").mkdir()
    for rel, text in case.files.items():
        p = root / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        if text.startswith("->"):
            p.symlink_to(text[2:])
        else:
            p.write_text(text)
    main_file = root / "in" / name
    main_file.write_text(case.main)
    return main_file


def argv(case: Case, main_file: Path, out: Path, model: Path) -> list[str]:
    extra = [a.replace("{in}", str(main_file.parent)) for a in case.extra]
    if case.command == "build":
        return ["build-subject", str(main_file), "--out", str(out), "--settings", "fast", *extra]
    if case.command == "simulate":
        extra.append("--no-render")
    return [case.command, str(main_file), "--model", str(model), "--out", str(out), "--timestep", "0.01", *extra]


def test_case_count():
    assert len(CASES) == 48


@pytest.mark.parametrize("name", sorted(CASES))
def test_bad_input(name, tmp_path, jaw_hyoid_folder, capsys):
    case = CASES[name]
    main_file = write_tree(tmp_path, case)
    before = tree_digest(tmp_path, jaw_hyoid_folder)
    rc = main(argv(case, main_file, tmp_path / "out", jaw_hyoid_folder))
    captured = capsys.readouterr()
    lines = captured.err.splitlines()
    assert rc == 2, captured.err
    assert len(lines) == 1 and lines[0].startswith("frankmj: error: "), captured.err
    assert "Traceback" not in captured.err and captured.out == ""
    for needle in case.needles:
        assert needle in lines[0], lines[0]
    assert tree_digest(tmp_path, jaw_hyoid_folder) == before


def test_any_template_runs_a_scenario_of_another_template(tmp_path, jaw_hyoid_folder, capsys):
    """The template check's override: the jaw_hyoid_tongue scenario runs on the jaw_hyoid model."""
    scn = tmp_path / "scenario.toml"
    scn.write_text(scenario('"jaw_hyoid"|"jaw_hyoid_tongue"'))
    out = tmp_path / "out"
    rc = main(["simulate", str(scn), "--model", str(jaw_hyoid_folder), "--out", str(out), "--timestep", "0.01", "--no-render",
               "--any-template"])
    assert rc == 0 and (out / "trajectory.npz").is_file()
    capsys.readouterr()
    assert main(["simulate", str(scn), "--model", str(jaw_hyoid_folder), "--out", str(tmp_path / "o2"), "--timestep", "0.01",
                 "--no-render"]) == 2
    scn.write_text(scenario('template = "jaw_hyoid"|'))  # a scenario that names no template runs on any model
    assert main(["simulate", str(scn), "--model", str(jaw_hyoid_folder), "--out", str(tmp_path / "o3"), "--timestep", "0.01",
                 "--no-render"]) == 0


def test_allow_outside_lets_a_subject_read_files_beside_it(tmp_path):
    from converter.subject.manifest import load_subject

    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "jaw.obj").write_text(CUBE_OBJ)
    (tmp_path / "in").mkdir()
    toml = tmp_path / "in" / "subject.toml"
    toml.write_text('allow_outside = true\n[organs.jaw]\nsurface = "../other/jaw.obj"\n')
    jaw = load_subject(toml).organs["jaw"]
    assert jaw.source == str((tmp_path / "other" / "jaw.obj").resolve())
    assert np.ptp(jaw.vertices, axis=0).tolist() == [50.0, 50.0, 50.0]
