"""The template report: mesh quality per soft part, mass properties per rigid part, function counts.

:func:`template_report` returns the JSON contract printed by ``frankmj template report --json``;
:func:`format_report` renders it as text with the thesis's template figures alongside.
"""

from __future__ import annotations

import numpy as np

from converter.quality import mesh_quality
from converter.template.model import SoftPart, Template

THESIS_TEMPLATE_QUALITY = {
    # Tang 2017, Tables 3.2 and 3.6 (template column); eta in [0, 1]; None where not given.
    "tongue": {"eta_mean": 0.4872, "eta_min": 0.0, "n_eta_lt_0_1": 20, "jr_min": 0.0054},
    "soft_palate": {"eta_mean": 0.7114, "eta_min": None, "n_eta_lt_0_1": 48, "jr_min": None},
    "face": {"eta_mean": 0.5388, "eta_min": None, "n_eta_lt_0_1": 77, "jr_min": None},
}
THESIS_DIFFERENCES = {
    "tongue": "FRANK's tongue posture differs slightly from both tongue.node and the rest posture "
              "tongue_rest_il01.txt (measured here with the Verdict nodal hex shape).",
    "soft_palate": "different mesh: the library's palateV2 polylines exist only in Java, so frankmj uses the "
                   "older softPalate_adjustV1 mesh whose landmark muscles are data files; FRANK's palate mesh "
                   "(eta_mean 71 %) is not in the library (palateV2 v9.3q gives 66.5 %).",
    "face": "same mesh as FRANK (badinface_oop_csa_midsagittal); eta_mean agrees to 0.01 %.",
}


# Tang 2017 Table A.1 (FRANK jaw/hyoid muscles): Fmax N, rest length l0 cm (right side), optimal and
# maximum length as ratios of l0, tendon ratio.
THESIS_TABLE_A1 = {
    "at": (158.00, 9.16, 0.97, 1.24, 0.50), "mt": (95.60, 8.47, 0.95, 1.34, 0.48),
    "pt": (75.60, 6.72, 0.93, 1.22, 0.51), "sm": (190.40, 5.70, 0.96, 1.25, 0.46),
    "dm": (81.60, 3.43, 0.97, 1.50, 0.29), "mp": (174.80, 5.38, 0.98, 1.23, 0.64),
    "sp": (28.67, 2.20, 1.11, 1.51, 0.00), "ip": (66.90, 2.96, 1.05, 1.38, 0.00),
    "ad": (40.00, 4.16, 1.18, 1.51, 0.00), "pd": (40.00, 8.72, 1.00, 1.28, 0.00),
    "pm": (35.40, 3.39, 1.10, 1.41, 0.00), "sh": (15.60, 10.32, 1.00, 1.28, 0.00),
}


def _world(t: Template, anchor) -> np.ndarray:
    part = t.rigid[anchor.part]
    return part.pose[:3, :3] @ anchor.local + part.pose[:3, 3]


def jaw_muscles_vs_table_a1(t: Template) -> dict:
    """Right-side jaw/hyoid muscles at the rest posture next to thesis Table A.1."""
    out = {}
    for m, (fmax, l0_cm, lopt_r, lmax_r, tr) in THESIS_TABLE_A1.items():
        mus = t.muscles.get(f"r{m}")
        if mus is None or mus.law is None:
            continue
        a, b = mus.fascicles[0]
        l0 = float(np.linalg.norm(_world(t, a) - _world(t, b)))
        out[m] = {
            "fmax_N": [mus.fmax, fmax],
            "rest_length_cm": [round(l0 * 100, 2), l0_cm],
            "lopt_over_l0": [round(mus.law.opt_length / l0, 3), lopt_r],
            "lmax_over_l0": [round(mus.law.max_length / l0, 3), lmax_r],
            "tendon_ratio": [mus.law.tendon_ratio, tr],
        }
    return out


def soft_part_quality(part: SoftPart, nodes: np.ndarray | None = None) -> dict:
    """Quality figures of one soft part (at its reference nodes unless ``nodes`` is given)."""
    q = mesh_quality(part.nodes if nodes is None else nodes, part.cells)
    return {
        "eta_mean": float(q.eta_mean),
        "eta_min": float(q.eta_min),
        "n_eta_lt_0_1": int(q.n_eta_lt_0_1),
        "jr_min": float(q.jr_min),
        "n_inverted": int(q.n_inverted),
        "volume_m3": float(q.volume),
    }


def template_report(t: Template) -> dict:
    """Per-part figures of a template as a JSON-ready dict (SI units; eta and JR as fractions)."""
    soft = {}
    for name, part in t.soft.items():
        q = soft_part_quality(part)
        entry = {
            "nodes": part.n_nodes,
            "elements": part.n_elements,
            "elements_by_type": {k: int(len(v)) for k, v in part.cells.items()},
            **q,
            "mass_kg": q["volume_m3"] * part.material.density,
            "material": part.material.kind,
            "inverted_handling": part.inverted_handling,
        }
        for cfg, nodes in part.configurations.items():
            entry[f"quality_at_{cfg}"] = soft_part_quality(part, nodes)
        if name in THESIS_TEMPLATE_QUALITY:
            entry["thesis"] = THESIS_TEMPLATE_QUALITY[name]
            entry["thesis_difference"] = THESIS_DIFFERENCES[name]
        soft[name] = entry
    rigid = {
        name: {"mass_kg": p.mass, "com_m": np.round(p.com, 7).tolist(), "fixed": p.fixed,
               "com_world_rest_m": np.round(p.pose[:3, :3] @ p.com + p.pose[:3, 3], 7).tolist()}
        for name, p in t.rigid.items()
    }
    muscles = sorted(t.muscles)
    return {
        "template": t.name,
        "soft": soft,
        "rigid": rigid,
        "muscles": {
            "count": len(muscles),
            "enabled": sum(m.enabled for m in t.muscles.values()),
            "fibre_segments": sum(m.n_segments for m in t.muscles.values()),
            "names": muscles,
        },
        "exciters": {"count": len(t.exciters), "names": sorted(t.exciters)},
        "attachments": {name: int(len(a.nodes)) for name, a in t.attachments.items()},
        "markers": {name: len(s.markers) for name, s in t.markers.items()},
        "skins": {name: {"vertices": int(len(s.mesh.vertices)), "masters": s.masters} for name, s in t.skins.items()},
        "jaw_muscles_vs_thesis_table_a1": jaw_muscles_vs_table_a1(t) if "jaw" in t.rigid else {},
        "notes": t.notes,
    }


def _pct(x: float | None) -> str:
    return "-" if x is None else f"{100 * x:.2f} %"


def format_report(r: dict) -> str:
    """Human-readable text of :func:`template_report`'s dict."""
    lines = [f"Template '{r['template']}' (SI units, Badin frame: +x posterior, +y right, +z up)", "", "Soft parts"]
    hdr = f"  {'part':<12} {'nodes':>6} {'elems':>6} {'volume cm3':>10} {'mass g':>7} {'eta_mean':>9} {'eta_min':>8} {'#<0.1':>6} {'JR_min':>8} {'inv':>4}"
    lines.append(hdr)

    def row(label: str, e: dict, nodes="", elems="") -> str:
        vol = f"{e['volume_m3'] * 1e6:10.2f}" if "volume_m3" in e else " " * 10
        mass = f"{e['mass_kg'] * 1e3:7.1f}" if "mass_kg" in e else " " * 7
        n = "-" if e.get("n_eta_lt_0_1") is None else str(e["n_eta_lt_0_1"])
        inv = str(e.get("n_inverted", "-"))
        return (f"  {label:<12} {nodes!s:>6} {elems!s:>6} {vol} {mass} {_pct(e['eta_mean']):>9} "
                f"{_pct(e['eta_min']):>8} {n:>6} {_pct(e['jr_min']):>8} {inv:>4}")

    for name, e in r["soft"].items():
        lines.append(row(name, e, e["nodes"], e["elements"]))
        for key, q in e.items():
            if key.startswith("quality_at_"):
                lines.append(row(f"  @{key[11:]}", q))
        if "thesis" in e:
            lines.append(row("  thesis", e["thesis"]))
            lines.append(f"    ({e['thesis_difference']})")
    lines += ["", "Rigid parts"]
    for name, e in r["rigid"].items():
        com = ", ".join(f"{c:.5f}" for c in e["com_m"])
        lines.append(f"  {name:<10} {'fixed' if e['fixed'] else 'dynamic':<8} mass {e['mass_kg']:.5f} kg  COM (body-local) ({com}) m")
    m = r["muscles"]
    lines += ["", f"Muscles: {m['count']} ({m['enabled']} enabled, {m['fibre_segments']} fibre segments); exciters: {r['exciters']['count']}"]
    lines.append("Attachments: " + ", ".join(f"{k} {v}" for k, v in r["attachments"].items()))
    if r["skins"]:
        lines.append("Skins: " + ", ".join(f"{k} ({v['vertices']} vertices; masters {', '.join(v['masters'])})" for k, v in r["skins"].items()))
    cmp = r.get("jaw_muscles_vs_thesis_table_a1", {})
    if cmp:
        lines += ["", "Jaw/hyoid muscles, right side at rest: ours | thesis Table A.1",
                  f"  {'':<4} {'Fmax N':>15} {'l0 cm':>13} {'Lopt/l0':>13} {'Lmax/l0':>13} {'T.R.':>11}"]
        for m, e in cmp.items():
            cells = [f"{e[k][0]:>6.4g} | {e[k][1]:<6.4g}" for k in ("fmax_N", "rest_length_cm", "lopt_over_l0", "lmax_over_l0", "tendon_ratio")]
            lines.append(f"  {m.upper():<4} " + " ".join(f"{c:>13}" for c in cells))
    for note in r["notes"]:
        lines.append(f"Note: {note}")
    return "\n".join(lines)
