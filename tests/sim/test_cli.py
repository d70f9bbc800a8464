"""The ``simulate`` and ``export-mjcf`` commands: the JSON contract of issue 3, rendered images,
the ``--timestep`` option and its checks."""

from __future__ import annotations

import json
from pathlib import Path

import mujoco
import numpy as np
import pytest

from converter.cli import main
from converter.errors import InputError
from converter.mjcf.writer import WriterOptions, check_timestep
from converter.sim.render import can_render

SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"
JSON_KEYS = {"stable", "t_end", "wall_s", "realtime_factor", "max_node_speed_m_s", "inverted_tets",
             "incisor_displacement_m", "tongue_dorsum_displacement_m"}


@pytest.mark.skipif(not can_render(), reason="no offscreen GL backend (set MUJOCO_GL=egl or osmesa)")
def test_simulate_json_contract_images_and_timestep(jht_folder, tmp_path, capsys):
    out = tmp_path / "a"
    rc = main(["simulate", str(SCENARIOS / "vowel_a.toml"), "--model", str(jht_folder), "--out", str(out),
               "--json", "--timestep", "0.01"])
    res = json.loads(capsys.readouterr().out)
    assert rc == 0 and JSON_KEYS <= set(res)
    assert res["stable"] and res["inverted_tets"] == 0 and res["timestep_s"] == 0.01
    assert res["steps_at_iteration_cap"] == 0  # every step's Newton solve converged within the cap
    assert res["t_end"] == pytest.approx(0.4)
    assert res["incisor_displacement_m"][2] < -3e-3  # /a/ opens the jaw at dt 10 ms too
    traj = np.load(out / "trajectory.npz")
    assert len(traj["time"]) == 41 and np.allclose(np.diff(traj["time"]), 0.01)
    import imageio.v3 as iio

    for cam in ("midsagittal", "oblique"):
        img = iio.imread(out / f"end_{cam}.png")
        assert img.shape[:2] == (480, 640)
        # not a blank frame: the bones and the tongue give many distinct colours
        assert img[..., :3].reshape(-1, 3).std(axis=0).min() > 10 and len(np.unique(img.reshape(-1, img.shape[-1]), axis=0)) > 500


@pytest.mark.parametrize(("dt", "words"), [(0.0, "positive"), (-0.005, "positive"), (float("nan"), "positive"),
                                          (5.0, "milliseconds"), (0.2, "larger than")])
def test_bad_timesteps_are_named(dt, words):
    with pytest.raises(InputError, match=words):
        check_timestep(dt)
    with pytest.raises(InputError, match=words):
        WriterOptions(timestep=dt)


def test_simulate_rejects_a_millisecond_timestep_and_writes_nothing(jht_folder, tmp_path, capsys):
    out = tmp_path / "never"
    rc = main(["simulate", str(SCENARIOS / "vowel_a.toml"), "--model", str(jht_folder), "--out", str(out),
               "--timestep", "5"])
    err = capsys.readouterr().err
    assert rc == 2 and "milliseconds" in err and "--timestep" in err and len(err.strip().splitlines()) == 1
    assert not out.exists()


def test_export_timestep(tmp_path, capsys):
    rc = main(["export-mjcf", "--template", "jaw_hyoid", "--timestep", "0.01", "--out", str(tmp_path / "jh")])
    text = capsys.readouterr().out
    assert rc == 0 and "dt 0.01 s" in text
    m = mujoco.MjModel.from_xml_path(str(tmp_path / "jh" / "model.xml"))
    assert m.opt.timestep == 0.01
    # the reload counts printed are those of the export's own from_xml_path check
    assert f"(reloaded from model.xml: nq {m.nq}, nv {m.nv}, nu {m.nu})" in text


def test_export_subject_path_errors(tmp_path, capsys):
    rc = main(["export-mjcf", "--subject", str(tmp_path / "nowhere"), "--out", str(tmp_path / "m")])
    err = capsys.readouterr().err
    assert rc == 2 and "subject.toml" in err and not (tmp_path / "m").exists()


def test_flex_preconditioner_warnings_are_explained_once(capsys):
    """MuJoCo's two warnings for the under-converged M + K seed solve print as one explained line."""
    import mujoco

    from converter.mjwarnings import once_handler

    before = mujoco.get_mju_user_warning()
    mujoco.set_mju_user_warning(once_handler())
    try:
        warn = mujoco.get_mju_user_warning()
        for _ in range(3):
            warn("Flex stiffness is too ill-conditioned for the effective-metric block preconditioner: x")
            warn("Inertia matrix is too close to singular, or the effective-metric solve failed to converge, "
                 "at DOF 1143. Check model.")
        warn("Nan, Inf or huge value in QACC at DOF 3. The simulation is unstable.")
    finally:
        mujoco.set_mju_user_warning(before)
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 2
    assert "harmless" in err[0] and "Newton solve still converges" in err[0]
    assert err[1].startswith("frankmj: MuJoCo warning (shown once): Nan, Inf or huge value in QACC")
