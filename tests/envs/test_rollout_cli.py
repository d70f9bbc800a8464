"""``frankmj rollout``: outputs, parallel workers, and a playable mp4 read back with imageio."""

from __future__ import annotations

import argparse
import json

import numpy as np
import pytest

from converter.envs.cli import add_commands
from converter.errors import InputError


def _run(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="frankmj")
    add_commands(parser.add_subparsers(dest="command"))
    args = parser.parse_args(["rollout", *argv])
    return args.func(args)


def test_rollout_writes_episodes_summary_and_mp4(jaw_hyoid_dir, tmp_path, capsys):
    import imageio.v2 as imageio

    out = tmp_path / "out"
    rc = _run([str(jaw_hyoid_dir), "--task", "posture", "--policy", "random", "--episodes", "2", "--seed", "7",
               "--out", str(out), "--time-limit", "0.1", "--video", "--video-size", "64x48", "--video-fps", "20",
               "--json"])
    assert rc == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary == json.loads((out / "summary.json").read_text())
    assert summary["episodes"] == 2 and summary["steps_per_episode"] == 20 and summary["env_steps"] == 40
    assert summary["steps_per_second"] > 0 and summary["diverged"] == 0
    assert summary["returns"][0] != summary["returns"][1]  # seeds 7 and 8
    z = np.load(out / "episode_0001.npz")
    assert z["actions"].shape == (20, 28) and z["rewards"].shape == (20,) and z["qpos"].shape == (21, 10)
    assert z["obs_markers"].shape[0] == 21 and z["time"][-1] == pytest.approx(0.1)
    assert float(z["rewards"].sum()) == pytest.approx(summary["returns"][1])
    for i in range(2):
        reader = imageio.get_reader(out / f"episode_{i:04d}.mp4")
        frames = [f for f in reader]
        meta = reader.get_meta_data()
        reader.close()
        assert len(frames) == 3  # t = 0, 0.05, 0.1 s: one frame every 10 control steps at 20 fps
        assert frames[0].shape == (48, 64, 3) and meta["fps"] == pytest.approx(20.0)
        assert frames[-1].std() > 1.0  # not a blank image
        assert summary["episode_results"][i]["video_frames"] == 3


def test_rollout_workers_match_in_process(jaw_hyoid_dir, tmp_path):
    """Episode i is seeded with seed + i: two spawned workers give the in-process results."""
    args = [str(jaw_hyoid_dir), "--task", "posture", "--policy", "random", "--episodes", "3", "--seed", "1",
            "--time-limit", "0.05", "--json"]
    assert _run(args + ["--out", str(tmp_path / "a")]) == 0
    assert _run(args + ["--out", str(tmp_path / "b"), "--workers", "2"]) == 0
    a = json.loads((tmp_path / "a" / "summary.json").read_text())
    b = json.loads((tmp_path / "b" / "summary.json").read_text())
    assert b["workers"] == 2 and a["returns"] == b["returns"]
    np.testing.assert_array_equal(np.load(tmp_path / "a" / "episode_0002.npz")["qpos"],
                                  np.load(tmp_path / "b" / "episode_0002.npz")["qpos"])


def test_rollout_open_loop_and_errors(jaw_hyoid_dir, tmp_path, capsys):
    out = tmp_path / "first"
    assert _run([str(jaw_hyoid_dir), "--task", "posture", "--policy", "random", "--out", str(out),
                 "--time-limit", "0.05"]) == 0
    assert "wrote" in capsys.readouterr().out
    replay = tmp_path / "replay"
    assert _run([str(jaw_hyoid_dir), "--task", "posture", "--policy", "open-loop", str(out / "episode_0000.npz"),
                 "--out", str(replay), "--time-limit", "0.05", "--json"]) == 0
    r1 = json.loads((out / "summary.json").read_text())["returns"]
    r2 = json.loads((replay / "summary.json").read_text())["returns"]
    assert r1 == pytest.approx(r2, abs=1e-12)
    with pytest.raises(InputError, match="open-loop needs one action file"):
        _run([str(jaw_hyoid_dir), "--task", "posture", "--policy", "open-loop", "--out", str(tmp_path / "x")])
    with pytest.raises(InputError, match="unknown task"):
        _run([str(jaw_hyoid_dir), "--task", "chew", "--out", str(tmp_path / "x")])
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match="model.json"):
        _run([str(tmp_path / "empty"), "--task", "posture", "--out", str(tmp_path / "x")])
    with pytest.raises(InputError, match="even"):
        _run([str(jaw_hyoid_dir), "--task", "posture", "--out", str(tmp_path / "x"), "--video",
              "--video-size", "65x48"])
