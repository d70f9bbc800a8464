"""The subject report (``DIR/report/``): thesis Table 3.5 (registration error per reference
component; partial organs over their overlap, with the all-vertex distance beside it) and Table 3.6
(FE mesh quality per soft part, template vs subject) as CSV and Markdown, ``inputs.md`` (the subject
surfaces: what was repaired in each, and the warnings), ``summary.json`` (``inputs``: the same), and PNG
overlays of the subject surfaces (black; the overlap of a partial organ solid, the rest grey) on the
registered parts (colours) in the mid-sagittal, axial and coronal planes through the subject's centre.

Distances in mm, mean ratios as fractions (the thesis uses %).
"""

from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from converter.subject.pipeline import SubjectResult

TABLE_35 = ("component", "geometry", "region", "d_mean_mm", "d_max_mm", "sigma_mm", "d_back_mean_mm", "aligned_d_mean_mm",
            "d_mean_all_mm", "d_max_all_mm")
TABLE_36 = ("part", "model", "eta_mean", "eta_min", "n_eta_lt_0_1", "inverted")
PLANES = {"sagittal": 1, "axial": 2, "coronal": 0}
PLOT_MARGIN = 0.04
"""Overlays show the subject surfaces' bounding box plus this margin (m)."""
"""Plane name -> normal axis in the Badin frame (x posterior, y right, z up)."""


def table_35(result: SubjectResult) -> list[dict[str, object]]:
    return [{"component": n, **r} for n, r in result.registration.items()]


def table_35_notes(result: SubjectResult) -> str:
    """What the Table 3.5 columns measure, and the overlap of each partial organ."""
    lines = ["", ("d_mean/d_max/sigma: distance (mm) from the registered template surface vertices to the subject surface; "
                  "d_back_mean: subject vertices to the registered surface; aligned_d_mean: d_mean before the non-rigid registration.")]
    for n, ov in result.overlaps.items():
        r = result.registration[n]
        lines.append(
            f"{n} is partial: its rows are measured over the overlap fixed after the alignment, before the registration "
            f"(vertices with a counterpart within {ov.distance_mm:g} mm, normals within 60 degrees, not at an open edge: "
            f"{ov.template_fraction:.0%} of the template {n}, {ov.subject_fraction:.0%} of the subject's). "
            f"Every subject vertex except those beyond the template's open edges ({r.get('all_fraction', 0):.0%} of them): "
            f"d_mean_all {r.get('d_mean_all_mm', float('nan')):.2f} mm, d_max_all {r.get('d_max_all_mm', float('nan')):.2f} mm "
            "- large where the subject has anatomy the template lacks.")
    turned = [n for n in result.targets if result.rewound.get(n)]
    if turned:
        lines.append("Subject surfaces rewound to wind like the template: " + ", ".join(
            f"{n} ({result.rewound[n]} faces, {result.flipped.get(n, 0)} components turned over)" for n in turned) + ".")
    return "\n".join(lines) + "\n"


def table_36(result: SubjectResult) -> list[dict[str, object]]:
    return [{"part": n, "model": which, **q[which]} for n, q in result.quality.items() for which in ("template", "subject")]


def _fmt(v: object) -> str:
    if isinstance(v, float):
        return f"{v:.3f}"
    return "" if v is None else str(v)


def markdown(rows: list[dict[str, object]], columns: tuple[str, ...]) -> str:
    head = "| " + " | ".join(columns) + " |\n|" + "---|" * len(columns) + "\n"
    return head + "".join("| " + " | ".join(_fmt(r.get(c, "")) for c in columns) + " |\n" for r in rows)


def write_table(folder: Path, stem: str, rows: list[dict[str, object]], columns: tuple[str, ...], title: str, notes: str = "") -> None:
    with open(folder / f"{stem}.csv", "w", newline="", encoding="utf-8") as f:
        w = csv.DictWriter(f, fieldnames=list(columns), extrasaction="ignore")
        w.writeheader()
        w.writerows(rows)
    (folder / f"{stem}.md").write_text(f"# {title}\n\n" + markdown(rows, columns) + notes, encoding="utf-8")


def _segments(vertices: np.ndarray, faces: np.ndarray, axis: int, value: float) -> np.ndarray:
    """Line segments (S, 2, 3) where the plane ``x[axis] = value`` cuts a triangle mesh."""
    import trimesh

    normal = np.zeros(3)
    normal[axis] = 1.0
    origin = np.zeros(3)
    origin[axis] = value
    try:
        return trimesh.intersections.mesh_plane(trimesh.Trimesh(vertices, faces, process=False), normal, origin)
    except (ValueError, IndexError):
        return np.zeros((0, 2, 3))


def plot_overlays(result: SubjectResult, folder: Path) -> list[Path]:
    """One PNG per plane: subject surfaces (black) and registered parts (colours), mm."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import LineCollection

    allt = np.concatenate([t.vertices for t in result.targets.values()])
    centre = 0.5 * (allt.min(axis=0) + allt.max(axis=0))
    colours = plt.get_cmap("tab10")
    out = []
    for k, (plane, axis) in enumerate(PLANES.items()):
        u, v = [a for a in range(3) if a != axis]
        fig, ax = plt.subplots(figsize=(6, 6), dpi=110)
        for i, (name, part) in enumerate(result.parts.items()):
            seg = _segments(result.positions[name], part.surface, axis, centre[axis])
            if len(seg):
                ax.add_collection(LineCollection(seg[:, :, [u, v]] * 1e3, colors=[colours(i % 10)], linewidths=1.0, label=name))
        for name, t in result.targets.items():
            ov = result.overlaps.get(name)
            pieces = [(t.faces, "k", "--", 0.7)] if ov is None else [(t.faces, "0.55", "--", 0.6), (ov.subject_faces, "k", "-", 0.9)]
            for faces, colour, style, width in pieces:
                seg = _segments(t.vertices, faces, axis, centre[axis])
                if len(seg):
                    ax.add_collection(LineCollection(seg[:, :, [u, v]] * 1e3, colors=colour, linewidths=width, linestyles=style))
        ax.autoscale()
        lo, hi = (allt.min(axis=0) - PLOT_MARGIN) * 1e3, (allt.max(axis=0) + PLOT_MARGIN) * 1e3
        ax.set_xlim(max(ax.get_xlim()[0], lo[u]), min(ax.get_xlim()[1], hi[u]))
        ax.set_ylim(max(ax.get_ylim()[0], lo[v]), min(ax.get_ylim()[1], hi[v]))
        ax.set_aspect("equal")
        lab = "xyz"
        ax.set_xlabel(f"{lab[u]} (mm)")
        ax.set_ylabel(f"{lab[v]} (mm)")
        partial = " (partial: overlap solid, rest grey)" if result.overlaps else ""
        ax.set_title(f"{result.subject.name}: {plane} plane {lab[axis]} = {centre[axis] * 1e3:.1f} mm\nsubject black dashed{partial}", fontsize=9)
        ax.legend(loc="best", fontsize=7)
        path = folder / f"overlay_{plane}.png"
        fig.savefig(path)
        plt.close(fig)
        out.append(path)
    return out


def inputs_markdown(result: SubjectResult) -> str:
    """``inputs.md``: per organ its source, geometry, repairs and warnings."""
    from converter.subject.pipeline import input_notes

    lines = [f"# Input surfaces of {result.subject.name}", ""]
    for name, info in input_notes(result.subject).items():
        lines.append(f"## {name} ({info['geometry']})")
        lines.append(f"source: `{info['source']}`")
        lines.append("")
        repairs, warnings = info["repairs"], info["warnings"]
        lines += [f"- repaired: {r}" for r in repairs] or ["- no repair needed"]  # type: ignore[union-attr]
        lines += [f"- **warning**: {w}" for w in warnings]  # type: ignore[union-attr]
        lines.append("")
    return "\n".join(lines)


def write_report(result: SubjectResult, folder: Path, model_path: str | None = None, plots: bool = True) -> dict[str, object]:
    """Write the report folder; returns the summary dict (also written as ``summary.json``)."""
    folder.mkdir(parents=True, exist_ok=True)
    write_table(folder, "table_3_5_registration", table_35(result), TABLE_35,
                f"Registration error of {result.subject.name} (thesis Table 3.5), mm", table_35_notes(result))
    write_table(folder, "table_3_6_quality", table_36(result), TABLE_36,
                f"FE mesh quality of {result.subject.name} vs the template (thesis Table 3.6)")
    (folder / "inputs.md").write_text(inputs_markdown(result), encoding="utf-8")
    if plots:
        plot_overlays(result, folder)
    summary = result.summary(model_path)
    (folder / "summary.json").write_text(json.dumps(summary, indent=1), encoding="utf-8")
    return summary
