"""Writing experiment outputs: CSV curves, PNG plots, tables (all into a user-chosen folder)."""

from __future__ import annotations

import csv
import json
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from converter.registration.elements import FloatArray, IntArray


def write_csv(path: Path, rows: Sequence[dict[str, object]]) -> Path:
    """Write dict rows (union of keys as header) to ``path``."""
    keys: list[str] = []
    for r in rows:
        keys += [k for k in r if k not in keys]
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=keys)
        w.writeheader()
        for r in rows:
            w.writerow({k: _plain(v) for k, v in r.items()})
    return path


def _plain(v: object) -> object:
    if isinstance(v, (np.floating, np.integer)):
        return v.item()
    return v


def write_json(path: Path, data: object) -> Path:
    path.write_text(json.dumps(data, indent=2, default=_plain))
    return path


def plot_curves(path: Path, curves: dict[str, list[dict[str, float]]], keys: Sequence[tuple[str, str]], title: str) -> Path:
    """One panel per ``(key, label)``; one line per method (dashed for all but the first)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(keys), figsize=(4.2 * len(keys), 3.4))
    for ax, (key, label) in zip(np.atleast_1d(axes), keys):
        for i, (method, hist) in enumerate(curves.items()):
            it = [h["iteration"] for h in hist]
            ax.plot(it, [h[key] for h in hist], "-" if i == 0 else "--", label=method)
        ax.set_xlabel("iteration")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    np.atleast_1d(axes)[0].legend()
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def plot_configurations(
    path: Path,
    panels: dict[str, dict[str, tuple[FloatArray, IntArray]]],
    target: tuple[FloatArray, IntArray] | None,
    colors: dict[str, str],
) -> Path:
    """3-D views of surface meshes per panel (``{panel: {component: (vertices m, faces)}}``), in mm."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    fig = plt.figure(figsize=(5.0 * len(panels), 5.0))
    allv = np.concatenate([v for p in panels.values() for v, _ in p.values()]) * 1e3
    lo, hi = allv.min(axis=0), allv.max(axis=0)
    mid, half = (lo + hi) / 2, (hi - lo).max() / 2
    for i, (title, comps) in enumerate(panels.items()):
        ax = fig.add_subplot(1, len(panels), i + 1, projection="3d")
        if target is not None:
            tv, tf = target
            ax.add_collection3d(Poly3DCollection(tv[tf] * 1e3, facecolor="tab:blue", alpha=0.08, edgecolor="none"))
        for name, (v, f) in comps.items():
            ax.add_collection3d(Poly3DCollection(v[f] * 1e3, facecolor=colors.get(name, "gold"), edgecolor="k", linewidths=0.15, alpha=0.9))
        for setter, m in zip((ax.set_xlim, ax.set_ylim, ax.set_zlim), mid):
            setter(m - half, m + half)
        ax.view_init(elev=12, azim=-60)
        ax.set_title(title)
        ax.set_xlabel("x (mm)")
        ax.set_ylabel("y (mm)")
        ax.set_zlabel("z (mm)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def format_table(rows: Sequence[dict[str, object]], columns: Sequence[tuple[str, str, str]]) -> str:
    """Plain-text table; ``columns`` are ``(key, header, format)``; missing values print as ``-``."""
    cells = [[h for _, h, _ in columns]]
    for r in rows:
        line = []
        for key, _, fmt in columns:
            v = r.get(key)
            line.append("-" if v is None else (format(v, fmt) if fmt else str(v)))
        cells.append(line)
    widths = [max(len(c[i]) for c in cells) for i in range(len(columns))]
    return "\n".join("  ".join(c[i].rjust(widths[i]) for i in range(len(columns))) for c in cells)
