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


# Tang 2017 Table A.6 (FRANK larynx muscles): Fmax N, rest length l0 cm, Lopt and Lmax as ratios of l0,
# tendon ratio; all Peck with passive fraction 0.2 and damping 0. Keys: frankmj's muscle name stems.
THESIS_TABLE_A6 = {
    "CPR": (1.00, 1.64, 0.95, 1.15, 0.10), "CPO": (1.00, 2.14, 0.95, 1.15, 0.10),
    "IAT": (1.00, 1.78, 0.95, 1.15, 0.10), "IAO": (1.00, 1.84, 0.95, 1.15, 0.10),
    "TS": (1.00, 1.96, 0.95, 1.15, 0.10), "TI": (1.00, 2.66, 0.95, 1.15, 0.10),
    "TE": (0.60, 1.92, 0.95, 1.15, 0.10), "TV": (1.00, 1.76, 0.95, 1.15, 0.10),
    "LC": (1.50, 0.91, 0.95, 1.15, 0.10), "PCO": (1.00, 1.92, 0.95, 1.15, 0.10),
    "ST": (0.75, 8.81, 0.95, 1.15, 0.10), "SteH": (0.50, 10.32, 0.95, 1.15, 0.10),
}
LARYNX_ABSENT_FROM_A6 = {
    "TE": "external thyroarytenoid: an FEM muscle of the laryngeal mucosa, which this slice does not build",
}
# Tang 2017 Table A.7 (FRANK ligaments): stiffness N/m. Keys: Table A.7 abbreviations (frankmj's names
# without the _L/_R side).
THESIS_TABLE_A7 = {
    "CTL": 100.0, "CTPL": 100.0, "CTAL": 100.0, "CAIL": 500.0, "CAML": 100.0, "CALL": 200.0, "CAAL": 100.0,
    "CAPL": 100.0, "TEL": 50.0, "TLL": 5.0, "TML": 5.0, "CLL": 5000.0, "CML": 50.0, "VL": 100.0, "HML": 100.0,
    "HLL": 100.0, "TAM1": 5.0, "TAM2": 5.0, "TPM1": 5.0, "TPM2": 5.0,
}


def larynx_vs_tables_a6_a7(t: Template) -> dict:
    """The larynx muscles (one per abbreviation, right side or midline) and ligaments next to thesis
    Tables A.6 and A.7, with the abbreviations of the tables that the template lacks."""
    from converter.template.larynx import CARTILAGES, name_stem

    muscles: dict[str, dict] = {}
    for name, m in sorted(t.muscles.items()):
        stem = name_stem(name)
        if m.structure != "larynx" or m.law is None or stem in muscles or name.endswith("_L"):
            continue
        l0 = m.law.opt_length  # QL2: lopt = length at load (= rest)
        ours = [m.fmax, round(l0 * 100, 2), 1.0, round(m.law.max_length / l0, 3), m.law.tendon_ratio]
        muscles[stem] = {"ours": ours, "passive_fraction": m.law.passive_fraction, "damping_Ns_per_m": m.law.damping,
                         "thesis": list(THESIS_TABLE_A6[stem]) if stem in THESIS_TABLE_A6 else None,
                         "full_name": m.full_name}
    ligaments: dict[str, dict] = {}
    for name, lig in sorted(t.ligaments.items()):
        stem = name_stem(name)
        if stem in THESIS_TABLE_A7 and stem not in ligaments:
            ligaments[stem] = {"stiffness_N_per_m": [lig.stiffness, THESIS_TABLE_A7[stem]],
                               "rest_length_mm": round(lig.rest_length * 1e3, 3)}
    absent = {k: LARYNX_ABSENT_FROM_A6.get(k, "not in tissues.csv") for k in THESIS_TABLE_A6 if k not in muscles}
    missing_lig = {k: ("the cricothyroid joint (a hinge here)" if k == "CLL" else "not in tissues.csv")
                   for k in THESIS_TABLE_A7 if k not in ligaments}
    parts = {n: t.rigid[n] for n in CARTILAGES if n in t.rigid}
    summary = {"cartilages": len(parts), "dynamic": sum(not p.fixed for p in parts.values()),
               "mass_kg": float(sum(p.mass for p in parts.values())),
               "muscles": sum(m.structure == "larynx" for m in t.muscles.values()),
               "ligaments": len(t.ligaments), "joints": len(t.joints)}
    return {"summary": summary, "muscles": muscles, "absent_muscles": absent, "ligaments": ligaments,
            "absent_ligaments": missing_lig, "columns": ["Fmax N", "l0 cm", "Lopt/l0", "Lmax/l0", "tendon ratio"]}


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
        "joints": {j.name: {"kind": j.kind, "part": j.part, "parent": j.parent, "origin_m": np.round(j.origin, 7).tolist(),
                          "axis": np.round(j.axis, 6).tolist(),
                          "range_deg": None if j.range is None else [round(float(np.degrees(a)), 3) for a in j.range],
                          "springs": list(j.springs)}
                   for j in t.joints.values()},
        "ligaments": {"count": len(t.ligaments), "names": sorted(t.ligaments)},
        "larynx_vs_thesis_tables_a6_a7": larynx_vs_tables_a6_a7(t) if "thyroid" in t.rigid else {},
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
    lar = r.get("larynx_vs_thesis_tables_a6_a7", {})
    if lar:
        n = lar["summary"]
        lines += ["", f"Larynx (QL2): {n['cartilages']} cartilages ({n['dynamic']} dynamic), {n['mass_kg'] * 1e3:.1f} g; "
                  f"{n['muscles']} muscles, {n['ligaments']} ligaments, {n['joints']} joints",
                  "Joints: " + ", ".join(f"{e['part']} {e['kind']} on {e['parent']}" for e in r["joints"].values()),
                  f"Ligaments: {r['ligaments']['count']} (tension-only springs)",
                  "", "Larynx muscles (right side or midline), QL2 law: ours | thesis Table A.6",
                  f"  {'':<5} {'Fmax N':>15} {'l0 cm':>13} {'Lopt/l0':>13} {'Lmax/l0':>13} {'T.R.':>11}"]
        for m, e in lar["muscles"].items():
            th = e["thesis"] or ["-"] * 5
            cells = [f"{o:>6.4g} | {x:<6}" if isinstance(x, str) else f"{o:>6.4g} | {x:<6.4g}" for o, x in zip(e["ours"], th)]
            lines.append(f"  {m:<5} " + " ".join(f"{c:>13}" for c in cells))
        for m, why in lar["absent_muscles"].items():
            lines.append(f"  {m:<5} absent: {why}")
        lines.append("Larynx ligaments, stiffness N/m: ours | Table A.7: " + ", ".join(
            f"{k} {v['stiffness_N_per_m'][0]:g} | {v['stiffness_N_per_m'][1]:g}" for k, v in lar["ligaments"].items()))
    for note in r["notes"]:
        lines.append(f"Note: {note}")
    return "\n".join(lines)
