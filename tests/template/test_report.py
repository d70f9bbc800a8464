"""The template report's JSON contract on the jaw-hyoid-tongue template."""

from __future__ import annotations

import json

import pytest

from converter.template.report import format_report, template_report


def test_report_contract_and_tongue_yardsticks(jaw_hyoid_tongue):
    r = json.loads(json.dumps(template_report(jaw_hyoid_tongue)))  # JSON-serialisable
    t = r["soft"]["tongue"]
    assert (t["nodes"], t["elements"]) == (948, 740)
    # rest posture tongue_rest_il01.txt, Verdict nodal hex shape (issue 2's independent measurement)
    assert t["eta_mean"] == pytest.approx(0.4908, abs=5e-5)
    assert t["eta_min"] == 0.0 and t["n_eta_lt_0_1"] == 26 and t["n_inverted"] == 2
    assert t["jr_min"] == pytest.approx(-0.0012, abs=5e-5)
    src = t["quality_at_tongue.node"]
    assert src["eta_mean"] == pytest.approx(0.4882, abs=5e-5) and src["n_eta_lt_0_1"] == 28
    assert src["eta_min"] == pytest.approx(0.021, abs=5e-4) and src["jr_min"] == pytest.approx(0.00536, abs=5e-5)
    assert t["volume_m3"] == pytest.approx(102.29e-6, rel=1e-4)
    assert t["mass_kg"] == pytest.approx(0.1064, rel=1e-3)
    assert t["thesis"]["eta_mean"] == 0.4872
    assert r["rigid"]["jaw"]["mass_kg"] == pytest.approx(0.2011, rel=1e-3)
    assert len(r["rigid"]["jaw"]["com_m"]) == 3
    assert r["attachments"]["tongue_jaw"] == 59 and r["attachments"]["tongue_hyoid"] == 56
    assert r["muscles"]["count"] == len(r["muscles"]["names"]) > 50
    cmp = r["jaw_muscles_vs_thesis_table_a1"]
    for m, e in cmp.items():
        assert e["fmax_N"][0] == pytest.approx(e["fmax_N"][1], abs=0.01), m
        assert e["tendon_ratio"][0] == e["tendon_ratio"][1], m
    # rest lengths agree with FRANK's within 10 % except the stylohyoid (FRANK's origin differs)
    assert all(abs(e["rest_length_cm"][0] / e["rest_length_cm"][1] - 1) < 0.1 for m, e in cmp.items() if m != "sh")
    text = format_report(r)
    assert "tongue" in text and "thesis" in text
