"""Full Badin and Ian subjects (slow: minutes on 2 cores): thesis §3.2 acceptance checks and /a/."""

from __future__ import annotations

from pathlib import Path

import pytest

FIXTURES = Path(__file__).parent / "fixtures"
SCENARIO = Path(__file__).resolve().parents[2] / "scenarios" / "vowel_a.toml"


def _check(result, folder: Path, complete_only: bool = True) -> None:
    for name, row in result.registration.items():
        if row["geometry"] == "complete" or not complete_only:
            assert row["d_mean_mm"] < 1.0, (name, row)
    for name, q in result.quality.items():
        assert q["subject"]["inverted"] == 0, (name, q)
        if name in result.targets:
            assert q["subject"]["eta_min"] >= 0.15 and q["subject"]["n_eta_lt_0_1"] == 0, (name, q)
        else:
            assert q["subject"]["n_eta_lt_0_1"] <= q["template"]["n_eta_lt_0_1"], (name, q)
    from converter.sim.cli import run_scenario

    sim = run_scenario(SCENARIO, folder, folder / "vowel_a", render=False)
    assert sim["stable"] and sim["inverted_tets"] == 0


@pytest.mark.slow
@pytest.mark.parametrize("subject", [
    "badin",
    pytest.param("ian", marks=pytest.mark.xfail(
        reason="issue 5 open: the tongue fits to 2.66 mm with the default grouping and 2 inverted "
               "tongue elements remain", strict=False)),
])
def test_real_subject(tmp_path, artisynth_dir, subject):
    from converter.subject.pipeline import BuildOptions, build_subject

    result, folder = build_subject(FIXTURES / subject / "subject.toml", tmp_path / subject, BuildOptions(settings="fast"))
    assert (folder / "model.xml").is_file() and (folder / "report" / "table_3_5_registration.md").is_file()
    _check(result, folder)
