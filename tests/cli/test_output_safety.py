"""Issue 14, the output-folder half: no command loses a user's data, and bad input fails at once.

Every case of :data:`BAD` and :data:`BAD_SUBJECT` runs through ``converter.cli.main`` and must exit 2
with one ``frankmj: error:`` line and leave the whole tmp tree unchanged (``refused`` in conftest).
The positive tests: rerunning a command into its own output replaces it and drops stale files,
``--force`` moves a foreign folder aside untouched, permissions follow the umask, a broken
``model.mjb`` falls back to ``model.xml`` with one warning and the same model.
"""

from __future__ import annotations

import json
import os
import shutil
import stat
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import mujoco
import numpy as np
import pytest

from converter.cli import main
from converter.errors import FormatError, InputError
from converter.outdir import MARKER, OutputFolder, read_marker

ROOT = Path(__file__).resolve().parents[2]


def _export(p, out) -> list:
    return ["export-mjcf", "--template", "jaw_hyoid", "--out", out]


def _sim(p, out, *extra) -> list:
    return ["simulate", p.scenario, "--model", p.model, "--out", out, "--no-render", "--timestep", "0.01", *extra]


def _roll(p, out, *extra) -> list:
    return ["rollout", p.model, "--task", "posture", "--out", out, "--time-limit", "0.02", *extra]


def _notes(p, name="notes") -> Path:
    d = p.root / name
    d.mkdir()
    (d / "keep.txt").write_text("the user's notes")
    return d


def _frankmj_output(p, command_argv: Callable, name: str) -> Path:
    out = p.root / name
    assert main([str(a) for a in command_argv(p, out)]) == 0
    return out


def _file(p) -> Path:
    f = p.root / "afile"
    f.write_text("x")
    return f


def _corrupt(p, name: str, data: bytes | None) -> Path:
    target = p.model / name
    if data is None:
        target.unlink()
    else:
        target.write_bytes(data)
    return p.model


def _edited_own_output(p) -> Path:
    out = _frankmj_output(p, _sim, "run")
    (out / "summary.json").write_text("{}")  # the user edited a file frankmj wrote
    return out


def _added_own_output(p) -> Path:
    out = _frankmj_output(p, _sim, "run")
    (out / "my_plot.png").write_bytes(b"png")
    return out


BROKEN_XML = b"<mujoco><worldbody><body></mujoco>"

#: (id, argv builder, words the error line must contain)
BAD: list[tuple[str, Callable, str]] = [
    ("export-foreign-folder", lambda p: _export(p, _notes(p)), "not a frankmj output"),
    ("export-cwd", lambda p: _export(p, "."), "current directory"),
    ("export-cwd-force", lambda p: _export(p, ".") + ["--force"], "current directory"),
    ("export-cwd-with-notes-force", lambda p: ((p.work / "keep.txt").write_text("n"), _export(p, p.work) + ["--force"])[1],
     "current directory"),
    ("export-parent-of-cwd-force", lambda p: _export(p, "..") + ["--force"], "current directory or one of its parents"),
    ("export-under-a-file", lambda p: _export(p, _file(p) / "sub"), "is a file"),
    ("export-onto-a-file", lambda p: _export(p, _file(p)), "not a folder"),
    ("export-symlink", lambda p: (os.symlink(_notes(p), p.root / "ln"), _export(p, p.root / "ln") + ["--force"])[1],
     "symbolic link"),
    ("export-unknown-template", lambda p: ["export-mjcf", "--template", "bogus", "--out", p.root / "o"], "unknown template"),
    ("export-timestep-too-small", lambda p: _export(p, p.root / "o") + ["--timestep", "1e-300"], "smaller than 0.0001"),
    ("export-into-other-command-output", lambda p: _export(p, _frankmj_output(p, _sim, "run")),
     "output of 'frankmj simulate'"),
    ("export-library-folder-force", lambda p: _export(p, os.environ["FRANKMJ_ARTISYNTH_DIR"]) + ["--force"], "input"),
    ("simulate-out-under-file", lambda p: _sim(p, _file(p) / "sub"), "is a file"),
    # a file system nobody can create folders in, though os.access says root may (Linux /proc)
    ("simulate-out-on-proc", lambda p: _sim(p, Path("/proc") / "frankmj-out"), "cannot be created"),
    ("simulate-out-is-model", lambda p: _sim(p, p.model, "--force"), "is an input"),
    ("simulate-out-holds-model", lambda p: _sim(p, p.root, "--force"), "input"),
    ("simulate-out-holds-scenario", lambda p: _sim(p, p.scenario.parent, "--force"), "holds an input"),
    ("simulate-foreign-folder", lambda p: _sim(p, _notes(p)), "not a frankmj output"),
    ("simulate-own-output-with-added-file", lambda p: _sim(p, _added_own_output(p)), "added"),
    ("simulate-own-output-with-edited-file", lambda p: _sim(p, _edited_own_output(p)), "changed"),
    ("simulate-timestep-1e-300", lambda p: _sim(p, p.root / "o", "--timestep", "1e-300"), "smaller than 0.0001"),
    ("simulate-timestep-milliseconds", lambda p: _sim(p, p.root / "o", "--timestep", "5"), "milliseconds"),
    ("simulate-missing-scenario", lambda p: _sim(p, p.root / "o")[:1] + [p.root / "none.toml"] + _sim(p, p.root / "o")[2:],
     "none.toml"),
    ("simulate-broken-model-json", lambda p: _sim((_corrupt(p, "model.json", b'{"nq": 1,'), p)[1], p.root / "o"),
     "model.json"),
    ("simulate-binary-model-json", lambda p: _sim((_corrupt(p, "model.json", b"\xff\xfe\x00"), p)[1], p.root / "o"),
     "model.json"),
    ("simulate-model-json-not-an-object", lambda p: _sim((_corrupt(p, "model.json", b"[1, 2]"), p)[1], p.root / "o"),
     "model.json"),
    ("simulate-no-model-json", lambda p: _sim((_corrupt(p, "model.json", None), p)[1], p.root / "o"), "model.json"),
    ("simulate-broken-model-xml", lambda p: _sim((_corrupt(p, "model.xml", BROKEN_XML), p)[1], p.root / "o"),
     "model.xml"),
    ("simulate-empty-model-xml", lambda p: _sim((_corrupt(p, "model.xml", b""), p)[1], p.root / "o"), "model.xml"),
    ("simulate-missing-model-folder", lambda p: ["simulate", p.scenario, "--model", p.root / "nowhere", "--out",
                                                 p.root / "o"], "nowhere"),
    ("rollout-bad-episodes", lambda p: _roll(p, p.root / "o", "--episodes", "0"), ">= 1"),
    ("rollout-bad-policy-kwargs", lambda p: _roll(p, p.root / "o", "--policy-kwargs", "{oops"), "JSON"),
    ("rollout-physics-timestep-too-small", lambda p: _roll(p, p.root / "o", "--physics-timestep", "1e-6"),
     "smaller than 0.0001"),
    ("rollout-out-is-model", lambda p: _roll(p, p.model, "--force"), "is an input"),
    ("rollout-foreign-folder", lambda p: _roll(p, _notes(p)), "not a frankmj output"),
    ("rollout-out-holds-open-loop-file", lambda p: _roll(p, _notes(p, "acts"), "--force", "--policy", "open-loop",
                                                         _actions(p.root / "acts")), "holds an input"),
    ("rollout-broken-model-json", lambda p: _roll((_corrupt(p, "model.json", b"{"), p)[1], p.root / "o"), "model.json"),
    ("rollout-broken-mjb-and-xml", lambda p: _roll((_corrupt(p, "model.mjb", b""), _corrupt(p, "model.xml", BROKEN_XML),
                                                    p)[2], p.root / "o"), "model.xml"),
    ("track-foreign-folder", lambda p: ["track", _inverse(p), "--model", p.model, "--out", _notes(p)],
     "not a frankmj output"),
    ("track-timestep-too-small", lambda p: ["track", _inverse(p), "--model", p.model, "--out", p.root / "o",
                                            "--timestep", "1e-5"], "smaller than 0.0001"),
    ("track-out-holds-scenario", lambda p: ["track", _inverse(p), "--model", p.model, "--out", p.scenario.parent,
                                            "--force"], "holds an input"),
    ("track-broken-model-json", lambda p: ["track", _inverse(p), "--model", _corrupt(p, "model.json", b"{]"), "--out",
                                           p.root / "o"], "model.json"),
    ("rollout-missing-trajectory", lambda p: ["rollout", p.model, "--task", "track", "--trajectory", p.root / "no.npz",
                                              "--out", p.root / "o"], "no.npz"),
    ("bench-registration-foreign-folder", lambda p: ["bench-registration", "synthetic", "--out", _notes(p)],
     "not a frankmj output"),
    ("bench-registration-cwd", lambda p: ["bench-registration", "synthetic", "--out", ".", "--force"], "current directory"),
    ("demo-foreign-folder", lambda p: ["demo", "--out", _notes(p)], "not a frankmj output"),
    ("demo-cwd", lambda p: ["demo", "--out", ".", "--force"], "current directory"),
]

INVERSE = """
[scenario]
name = "jh_track"
template = "jaw_hyoid"
[protocol]
settle = 0.01
ramp_end = 0.02
end = 0.03
[activations]
bi_ad = 0.2
[targets]
source = "forward"
jaw = ["marker_lowerincisor"]
"""


def _inverse(p) -> Path:
    path = p.scenario.parent / "track.toml"
    path.write_text(INVERSE)
    return path


def _actions(folder: Path) -> Path:
    path = folder / "actions.npz"
    np.savez(path, time=np.array([0.0]), actions=np.zeros((1, 28)))
    return path


@pytest.mark.parametrize(("build", "words"), [c[1:] for c in BAD], ids=[c[0] for c in BAD])
def test_bad_input_is_one_line_and_changes_nothing(place, refused, build, words):
    line = refused(build(place))
    assert words in line, line


#: build-subject and export-mjcf --subject cases: (id, argv builder from (place, subject.toml), words)
BAD_SUBJECT: list[tuple[str, Callable, str]] = [
    ("build-subject-out-is-subject-folder", lambda p, t: ["build-subject", t, "--out", t.parent], "holds an input"),
    ("build-subject-out-is-subject-folder-force", lambda p, t: ["build-subject", t, "--out", t.parent, "--force"],
     "holds an input"),
    ("build-subject-out-is-a-mesh", lambda p, t: ["build-subject", t, "--out", next(t.parent.glob("*.obj")), "--force"],
     "input"),
    ("export-subject-out-is-subject-folder", lambda p, t: ["export-mjcf", "--subject", t.parent, "--out", t.parent],
     "holds an input"),
    ("build-subject-simulate-missing-scenario", lambda p, t: ["build-subject", t, "--out", p.root / "o", "--simulate",
                                                              p.root / "missing.toml"], "missing.toml"),
    ("build-subject-simulate-broken-scenario", lambda p, t: ((p.root / "bad.toml").write_text("[scenario\n"),
                                                             ["build-subject", t, "--out", p.root / "o", "--simulate",
                                                              p.root / "bad.toml"])[1], "bad.toml"),
    ("build-subject-timestep-too-small", lambda p, t: ["build-subject", t, "--out", p.root / "o", "--timestep", "1e-5"],
     "smaller than 0.0001"),
    ("build-subject-foreign-folder", lambda p, t: ["build-subject", t, "--out", _notes(p)], "not a frankmj output"),
    ("build-subject-out-under-file", lambda p, t: ["build-subject", t, "--out", _file(p) / "m"], "is a file"),
]


@pytest.mark.parametrize(("build", "words"), [c[1:] for c in BAD_SUBJECT], ids=[c[0] for c in BAD_SUBJECT])
def test_bad_subject_input_is_one_line_and_changes_nothing(place, refused, subject_master, build, words):
    line = refused(build(place, place.subject(subject_master)))
    assert words in line, line


def test_bad_input_cases_counted():
    assert len(BAD) + len(BAD_SUBJECT) == 56


# -- positive behaviour ----------------------------------------------------------------------------
def test_rerun_replaces_own_output_and_drops_stale_files(place, capsys):
    out = place.root / "roll"
    assert main([str(a) for a in _roll(place, out, "--episodes", "3")]) == 0
    assert {p.name for p in out.iterdir()} == {MARKER, "summary.json", "episode_0000.npz", "episode_0001.npz",
                                               "episode_0002.npz"}
    assert main([str(a) for a in _roll(place, out, "--episodes", "1")]) == 0
    assert {p.name for p in out.iterdir()} == {MARKER, "summary.json", "episode_0000.npz"}  # no stale episodes
    assert json.loads((out / "summary.json").read_text())["episodes"] == 1
    assert sorted(p.name for p in place.root.iterdir()) == ["inputs", "model", "roll", "work"]  # nothing left beside
    marker = read_marker(out)
    assert marker["command"] == "rollout" and set(marker["files"]) == {"summary.json", "episode_0000.npz"}
    sim = place.root / "sim"
    assert main([str(a) for a in _sim(place, sim)[:-3] + ["--timestep", "0.01"]]) == 0  # with images if it can render
    assert main([str(a) for a in _sim(place, sim)]) == 0  # --no-render: an earlier run's PNGs must go
    assert sorted(p.name for p in sim.iterdir()) == sorted([MARKER, "summary.json", "trajectory.npz"])


def test_export_into_own_output_and_an_empty_folder(place, capsys):
    out = place.root / "empty"
    out.mkdir()
    assert main([str(a) for a in _export(place, out)]) == 0
    first = read_marker(out)
    assert first["command"] == "export-mjcf" and "model.xml" in first["files"] and "assets/jaw.obj" in first["files"]
    assert main([str(a) for a in _export(place, out)]) == 0
    assert mujoco.MjModel.from_xml_path(str(out / "model.xml")).nu == 28


def test_force_moves_a_foreign_folder_aside_untouched(place, capsys):
    notes = _notes(place)
    assert main([str(a) for a in _sim(place, notes, "--force")]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    backups = [p for p in place.root.iterdir() if p.name.startswith("notes.backup-")]
    assert len(backups) == 1 and (backups[0] / "keep.txt").read_text() == "the user's notes"
    assert [line for line in err if "moved the existing" in line] == [
        f"frankmj: warning: moved the existing {notes} aside to {backups[0]} (it is not a frankmj output)"]
    assert (notes / "trajectory.npz").is_file() and not (notes / "keep.txt").exists()
    # another command's output is foreign too: kept aside, not deleted
    assert main([str(a) for a in _roll(place, notes, "--force")]) == 0
    assert len([p for p in place.root.iterdir() if p.name.startswith("notes.backup-")]) == 2


@pytest.mark.parametrize("umask", [0o022, 0o077])
def test_permissions_follow_the_umask(place, umask):
    old = os.umask(umask)
    try:
        out = place.root / "deep" / "er" / "sim"
        assert main([str(a) for a in _sim(place, out)]) == 0
    finally:
        os.umask(old)
    assert stat.S_IMODE(out.stat().st_mode) == 0o777 & ~umask
    assert stat.S_IMODE((out / "summary.json").stat().st_mode) == 0o666 & ~umask
    assert stat.S_IMODE((place.root / "deep").stat().st_mode) == 0o777 & ~umask


def test_an_error_while_writing_leaves_nothing_and_keeps_the_old_output(place):
    out = place.root / "new" / "out"
    folder = OutputFolder(out, "simulate")
    with pytest.raises(RuntimeError), folder.writing() as staging:
        (staging / "half.npz").write_text("half")
        raise RuntimeError("disk full")
    assert not (place.root / "new").exists()  # the parent created for it went too
    assert main([str(a) for a in _sim(place, place.root / "old")]) == 0
    before = (place.root / "old" / "trajectory.npz").read_bytes()
    again = OutputFolder(place.root / "old", "simulate")
    with pytest.raises(RuntimeError), again.writing() as staging:
        (staging / "trajectory.npz").write_text("new")
        raise RuntimeError("interrupted")
    assert (place.root / "old" / "trajectory.npz").read_bytes() == before
    assert sorted(p.name for p in place.root.iterdir()) == ["inputs", "model", "old", "work"]


@pytest.mark.parametrize("damage", [b"", b"MJB", None])
def test_a_broken_mjb_falls_back_to_the_matching_xml(place, capsys, damage):
    from converter import envs
    from converter.cli import _log_warnings_to_stderr
    from converter.mjcf.export import load_model, load_spec

    good = load_model(place.model)
    mjb = place.model / "model.mjb"
    mjb.write_bytes(damage if damage is not None else mjb.read_bytes()[: mjb.stat().st_size // 2])
    _log_warnings_to_stderr()
    fallback = load_model(place.model)
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"frankmj: warning: {mjb}: ") and "compiled model.xml" in err[0]
    assert (fallback.nq, fallback.nv, fallback.nu) == (good.nq, good.nv, good.nu)
    xml = load_spec(place.model).compile()
    data = [mujoco.MjData(m) for m in (good, fallback, xml)]
    for m, d in zip((good, fallback, xml), data):
        d.ctrl[:] = 0.3
        mujoco.mj_step(m, d, 10)
    assert np.array_equal(data[1].qpos, data[2].qpos)  # exactly the matching XML's model
    assert np.allclose(good.qpos0, fallback.qpos0, atol=1e-6)
    env = envs.load(place.model, "posture")  # the environments fall back the same way
    assert env.physics.model.nq == good.nq
    assert len(capsys.readouterr().err.strip().splitlines()) == 1
    assert main([str(a) for a in _sim(place, place.root / "o")]) == 0
    assert sum("warning" in line for line in capsys.readouterr().err.splitlines()) == 1


def test_broken_model_files_are_format_errors_in_the_library(place):
    from converter import envs
    from converter.mjcf.export import load_index, load_model

    (place.model / "model.xml").write_bytes(BROKEN_XML)
    with pytest.raises(FormatError, match="model.xml: not a valid MuJoCo model"):
        load_model(place.model)
    (place.model / "model.json").write_text('{"nq": ')
    with pytest.raises(FormatError, match=r"model.json:1: not valid JSON"):
        load_index(place.model)
    with pytest.raises(FormatError, match="model.json"):
        envs.load(place.model, "posture")
    with pytest.raises(InputError, match="no such model folder"):
        envs.load(place.root / "nowhere", "posture")


def test_build_subject_into_its_own_output_and_simulate(place, subject_master, capsys):
    toml = place.subject(subject_master)
    out = place.root / "subject_model"
    argv = ["build-subject", toml, "--out", out, "--settings", "fast", "--json", "--simulate", place.scenario]
    assert main([str(a) for a in argv]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["simulation"]["stable"] and (out / "report" / "jh" / "trajectory.npz").is_file()
    assert read_marker(out)["command"] == "build-subject"
    assert main([str(a) for a in argv[:-2]]) == 0  # again, without --simulate: the old run is gone
    assert not (out / "report" / "jh").exists() and (out / "report" / "summary.json").is_file()
    assert sorted(p.name for p in place.root.iterdir()) == ["inputs", "model", "subj", "subject_model", "work"]


def test_rollout_counts_benign_warnings_per_episode(place):
    from converter import envs
    from converter.envs.policies import ZeroPolicy
    from converter.envs.rollout import run_episode

    env = envs.load(place.model, "posture", environment_kwargs={"time_limit": 0.02})
    env.physics.benign_warnings = 5  # as if earlier episodes had counted five
    assert run_episode(env, ZeroPolicy(), seed=0)["benign_warnings"] == 0


def test_mujoco_warnings_once_per_process_also_after_dm_control(place, capsys):
    from converter import envs

    envs.load(place.model, "posture")  # dm_control's import installed its absl handler before this
    handler = mujoco.get_mju_user_warning()
    assert getattr(handler, "frankmj_once", False)
    for _ in range(3):  # e.g. the same warning after every env reset
        handler("Nan, Inf or huge value in QACC at DOF 0. The simulation is unstable.")
    assert len(capsys.readouterr().err.strip().splitlines()) == 1


def test_seed_help_says_what_it_seeds(capsys):
    with pytest.raises(SystemExit):
        main(["rollout", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "random_start" in text and "random policy" in text and "changes nothing" in text


def test_progress_only_on_a_terminal_and_never_with_json(monkeypatch, capsys):
    from converter.progress import stage_printer, time_bar, wanted

    class Tty:
        def isatty(self) -> bool:
            return True

        def write(self, text: str) -> int:
            sys.__stdout__.flush()
            return len(text)

        def flush(self) -> None:
            pass

    assert not wanted()  # pytest's captured stderr is not a terminal
    monkeypatch.setattr(sys, "stderr", Tty())
    assert wanted() and not wanted(json_output=True)
    monkeypatch.undo()
    stage_printer(False)("quiet")
    stage_printer(True)("registering")
    update, close = time_bar(0.1, "simulate x", True)
    update(0.05)
    close()
    err = capsys.readouterr().err
    assert "quiet" not in err and "frankmj: registering" in err and "simulate x" in err


def test_stage_bars_show_one_stage_at_a_time(monkeypatch):
    from converter import progress

    opened: list[str] = []
    closed: list[str] = []

    class Bar:
        def __init__(self, total=None, desc="", **_kw) -> None:
            self.total, self.desc, self.n = total, desc, 0
            opened.append(desc)

        def refresh(self) -> None:
            pass

        def close(self) -> None:
            closed.append(self.desc)

    import tqdm

    monkeypatch.setattr(tqdm, "tqdm", Bar)
    bars, close = progress.stage_bars(True)
    bars("build the template", 0, 1)
    bars("build the template", 1, 1)
    bars("register bones", 3, 36)
    assert opened == ["build the template", "register bones"] and closed == ["build the template"]
    close()
    assert closed == ["build the template", "register bones"]


def test_example_rollout_takes_the_model_from_argv_or_env(tmp_path):
    env = {k: v for k, v in os.environ.items() if k != "FRANKMJ_MODEL_DIR"}
    env["PYTHONPATH"] = str(ROOT)
    run = subprocess.run([sys.executable, str(ROOT / "scenarios" / "example_rollout.py")], env=env, cwd=tmp_path,
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 2 and "FRANKMJ_MODEL_DIR" in run.stderr
    assert "/work/" not in (ROOT / "scenarios" / "example_rollout.py").read_text()
