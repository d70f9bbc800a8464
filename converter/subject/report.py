"""The subject report (``DIR/report/``): thesis Table 3.5 (registration error per reference
component) and Table 3.6 (FE mesh quality per soft part, template vs subject) as CSV and Markdown,
``summary.json``, and PNG overlays of the subject surfaces (black) on the registered parts
(colours) in the mid-sagittal, axial and coronal planes through the subject's centre.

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

TABLE_35 = ("component", "geometry", "d_mean_mm", "d_max_mm", "sigma_mm", "d_back_mean_mm", "aligned_d_mean_mm")
TABLE_36 = ("part", "model", "eta_mean", "eta_min", "n_eta_lt_0_1", "inverted")
PLANES = {"sagittal": 1, "axial": 2, "coronal": 0}
"""Plane name -> normal axis in the Badin frame (x posterior, y right, z up)."""


def table_35(result: SubjectResult) -> list[dict[str, object]]:
    return [{"component": n, **r} for n, r in result.registration.items()]


def table_36(result: SubjectResult) -> list[dict[str, object]]:
    return [{"part": n, "model": which, **q[which]} for n, q in result.quality.items() for which in ("template", "subject")]


def _fmt(v: object) -> str:
    if isinstance(v, float):
        return f"{v:.3f}"
    return str(v)


def markdown(rows: list[dict[str, object]], columns: tuple[str, ...]) -> str:
    head = "| " + " | ".join(columns) + " |\n|" + "---|" * len(columns) + "\n"
    return head + "".join("| " + " | ".join(_fmt(r.get(c, "")) for c in columns) + " |\n" for r in rows)


def write_table(folder: Path, stem: str, rows: list[dict[str, object]], columns: tuple[str, ...], title: str) -> None:
    with open(folder / f"{stem}.csv", "w", newline="", encoding="utf-8") as f:
        w = csv.DictWriter(f, fieldnames=list(columns), extrasaction="ignore")
        w.writeheader()
        w.writerows(rows)
    (folder / f"{stem}.md").write_text(f"# {title}\n\n" + markdown(rows, columns), encoding="utf-8")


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
            seg = _segments(t.vertices, t.faces, axis, centre[axis])
            if len(seg):
                ax.add_collection(LineCollection(seg[:, :, [u, v]] * 1e3, colors="k", linewidths=0.6, linestyles="--"))
        ax.autoscale()
        ax.set_aspect("equal")
        lab = "xyz"
        ax.set_xlabel(f"{lab[u]} (mm)")
        ax.set_ylabel(f"{lab[v]} (mm)")
        ax.set_title(f"{result.subject.name}: {plane} plane {lab[axis]} = {centre[axis] * 1e3:.1f} mm (subject dashed)")
        ax.legend(loc="best", fontsize=7)
        path = folder / f"overlay_{plane}.png"
        fig.savefig(path)
        plt.close(fig)
        out.append(path)
    return out


def write_report(result: SubjectResult, folder: Path, model_path: str | None = None, plots: bool = True) -> dict[str, object]:
    """Write the report folder; returns the summary dict (also written as ``summary.json``)."""
    folder.mkdir(parents=True, exist_ok=True)
    write_table(folder, "table_3_5_registration", table_35(result), TABLE_35,
                f"Registration error of {result.subject.name} (thesis Table 3.5), mm")
    write_table(folder, "table_3_6_quality", table_36(result), TABLE_36,
                f"FE mesh quality of {result.subject.name} vs the template (thesis Table 3.6)")
    if plots:
        plot_overlays(result, folder)
    summary = result.summary(model_path)
    (folder / "summary.json").write_text(json.dumps(summary, indent=1), encoding="utf-8")
    return summary
