"""Time plots of a tracking run (matplotlib, Agg backend): activations per muscle group with its
left and right sides, and the tracking error per component (part) over time.

Times in seconds, activations in [0, 1], errors given in metres and drawn in millimetres.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

SIDE_STYLE = {"left": ("tab:blue", "left"), "right": ("tab:red", "right"), "both": ("k", "left = right / midline")}


@dataclass(frozen=True)
class GroupSide:
    """Where a control sits: its muscle ``group`` and ``side`` ("left", "right" or "both")."""

    group: str
    side: str


def group_sides(names: list[str]) -> dict[str, GroupSide]:
    """The group and side of each control name: ``GGP_L``/``GGP_R`` (tongue) and ``lat``/``rat``
    (jaw: left/right anterior temporal) pair into the groups ``GGP`` and ``at`` when both sides are
    controls; any other name (an exciter group such as ``GGP`` or ``bi_ad``, both sides at one level
    under ``bilateral = true``, or a midline muscle) is its own group with side "both"."""
    present = set(names)
    out = {}
    for n in names:
        if n.endswith(("_L", "_R")) and n[:-2] + ("_R" if n.endswith("_L") else "_L") in present:
            out[n] = GroupSide(n[:-2], "left" if n.endswith("_L") else "right")
        elif n[:1] in ("l", "r") and len(n) > 1 and ("r" if n[0] == "l" else "l") + n[1:] in present:
            out[n] = GroupSide(n[1:], "left" if n[0] == "l" else "right")
        else:
            out[n] = GroupSide(n, "both")
    return out


def plot_activations(path: str | Path, time: np.ndarray, activations: np.ndarray, names: list[str], *,
                     predefined: dict[str, float] | None = None, predefined_time: np.ndarray | None = None,
                     predefined_levels: np.ndarray | None = None, threshold: float = 0.01, title: str = "") -> Path:
    """One panel per muscle group whose activation exceeds ``threshold`` (or that has a predefined
    level): left side blue (wider), right red, a bilateral control black; predefined levels dashed grey (a
    constant per name in ``predefined``, or ``predefined_levels`` (F', nc) at ``predefined_time``).
    Thesis Fig. 3.24 / 5.6 / 5.8 style (estimated solid, predefined dashed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sides = group_sides(names)
    groups: dict[str, list[int]] = {}
    for j, n in enumerate(names):
        if activations[:, j].max(initial=0.0) > threshold or (predefined and n in predefined):
            groups.setdefault(sides[n].group, []).append(j)
    ncol = min(4, max(1, len(groups)))
    nrow = max(1, -(-len(groups) // ncol))
    fig, axes = plt.subplots(nrow, ncol, figsize=(3.0 * ncol, 2.2 * nrow + 0.6), sharex=True, squeeze=False)
    top = max([activations[:, j].max() for js in groups.values() for j in js] + [threshold]) * 1.1
    for ax, (group, cols) in zip(axes.flat, groups.items()):
        for k, j in enumerate(cols):
            side = sides[names[j]].side
            colour, label = SIDE_STYLE[side]
            lw = 2.4 if side == "left" else 1.2  # the left side drawn wider, so equal sides both show
            pre = "predefined" if k == 0 else None
            ax.plot(time, activations[:, j], "-", color=colour, lw=lw, label=label)
            if predefined_levels is not None and predefined_time is not None:
                ax.plot(predefined_time, predefined_levels[:, j], "--", color="0.4", lw=1.0, label=pre, zorder=3)
            elif predefined and names[j] in predefined:
                ax.axhline(predefined[names[j]], ls="--", color="0.4", lw=1.0, label=pre, zorder=3)
        ax.set_title(group, fontsize=9)
        ax.set_ylim(0.0, top)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=6, loc="upper left")
    for ax in axes.flat[len(groups):]:
        ax.set_visible(False)
    for ax in axes[-1]:
        ax.set_xlabel("time (s)")
    for ax in axes[:, 0]:
        ax.set_ylabel("activation")
    if not groups:
        axes[0, 0].text(0.5, 0.5, f"no activation above {threshold:g}", ha="center", va="center",
                        transform=axes[0, 0].transAxes)
    head = "estimated activations per group (solid)" + (", predefined dashed" if predefined or predefined_levels is not None else "")
    fig.suptitle(f"{title}: {head}\n(cf. thesis Fig. 3.24, Fig. 5.8)" if title else f"{head}\n(cf. thesis Fig. 3.24, Fig. 5.8)",
                 fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=120, facecolor="white")
    plt.close(fig)
    return Path(path)


def plot_errors(path: str | Path, time: np.ndarray, errors: np.ndarray, parts: list[str], title: str = "") -> Path:
    """Tracking error per component over time: the mean over each part's markers of |x - x*|
    (``errors`` (F, nm) m, ``parts`` (nm,) the part of each marker) as a line, +- one standard
    deviation shaded, in mm (thesis Fig. 4.6)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 3.6))
    cmap = plt.get_cmap("tab10")
    for k, p in enumerate(dict.fromkeys(parts)):
        e = 1e3 * errors[:, [i for i, q in enumerate(parts) if q == p]]
        mean, sd = e.mean(axis=1), e.std(axis=1)
        ax.plot(time, mean, color=cmap(k % 10), label=f"{p} ({e.shape[1]} markers)")
        ax.fill_between(time, np.maximum(mean - sd, 0.0), mean + sd, color=cmap(k % 10), alpha=0.2, lw=0)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("marker error |x - x*| (mm)")
    head = "tracking error per component, mean +- sd (cf. thesis Fig. 4.6)"
    ax.set_title(f"{title}: {head}" if title else head, fontsize=9)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120, facecolor="white")
    plt.close(fig)
    return Path(path)
