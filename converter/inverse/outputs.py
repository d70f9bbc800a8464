"""Tracking outputs: CSV tables, the trajectory archive, plots and the summary dict."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from converter.inverse.tracker import TrackingResult


def summary(result: TrackingResult, threshold: float = 0.01, predefined: dict[str, float] | None = None) -> dict:
    """The ``frankmj track --json`` summary (errors in mm over the tracked frames, and at the end)."""
    run = result.error_stats("tracked")
    end = result.error_stats("end")
    sim_t = float(result.time[-1] - result.time[0])
    active = result.active_controls(threshold)
    out = {
        "mean_error_mm": round(run["mean_mm"], 4),
        "sd_error_mm": round(run["sd_mm"], 4),
        "per_part_mm": {p: {"mean": round(v["mean_mm"], 4), "sd": round(v["sd_mm"], 4)} for p, v in run["per_part"].items()},
        "end_mean_error_mm": round(end["mean_mm"], 4),
        "end_sd_error_mm": round(end["sd_mm"], 4),
        "end_per_part_mm": {p: {"mean": round(v["mean_mm"], 4), "sd": round(v["sd_mm"], 4)} for p, v in end["per_part"].items()},
        "active_muscles": active,
        "max_activation": {n: round(float(v), 4) for n, v in zip(result.control_names, result.activations.max(axis=0))},
        "wall_s": round(result.wall_s, 2),
        "realtime_factor": round(sim_t / result.wall_s, 4) if result.wall_s > 0 else None,
        "ms_per_step": {k: round(v, 2) for k, v in result.timing.per_step_ms().items()},
        "tracked_steps": int(result.timing.n_tracked),
        # real steps MuJoCo finished at zero solver iterations (the presolved warm start certified)
        "certified_steps": int(result.timing.n_certified),
        "linearizations": int(result.timing.n_linearizations),
        "derivative_refreshes": int(result.timing.n_refreshes),
        "stable": bool(result.stable),
        "qp_failures": int(result.qp_failures),
        "max_velocity_prediction_error_m_s": float(result.prediction_error.max()),
        "t_end": float(result.time[-1]),
        "n_markers": len(result.marker_names),
        "n_controls": len(result.control_names),
    }
    if predefined is not None:
        pre = sorted(n for n, v in predefined.items() if v > threshold)
        out["predefined_active"] = pre
        out["active_set_matches"] = sorted(active) == pre
    return out


def write_csvs(result: TrackingResult, out: Path) -> list[Path]:
    """activations.csv (time, one column per control) and errors.csv (mm: mean, per part, per marker)."""
    out.mkdir(parents=True, exist_ok=True)
    a_path, e_path = out / "activations.csv", out / "errors.csv"
    head = "time_s," + ",".join(result.control_names)
    np.savetxt(a_path, np.column_stack([result.time, result.activations]), delimiter=",", header=head,
               comments="", fmt="%.6g")
    parts = list(dict.fromkeys(result.marker_parts))
    cols = [result.errors.mean(axis=1)]
    for p in parts:
        ix = [i for i, q in enumerate(result.marker_parts) if q == p]
        cols.append(result.errors[:, ix].mean(axis=1))
    cols += list(result.errors.T)
    head = "time_s,mean_mm," + ",".join(f"{p}_mean_mm" for p in parts) + "," + ",".join(f"{n}_mm" for n in result.marker_names)
    np.savetxt(e_path, np.column_stack([result.time] + [1e3 * c for c in cols]), delimiter=",", header=head,
               comments="", fmt="%.6g")
    return [a_path, e_path]


def write_trajectory(result: TrackingResult, path: Path) -> Path:
    """trajectory.npz (written atomically)."""
    part = path.with_name(path.stem + ".part.npz")
    np.savez_compressed(part, time=result.time, qpos=result.qpos, activations=result.activations,
                        control_names=np.array(result.control_names), control_forces=result.control_forces,
                        marker_names=np.array(result.marker_names), marker_parts=np.array(result.marker_parts),
                        marker_positions=result.marker_positions, target_positions=result.target_positions,
                        errors=result.errors, tracked=result.tracked)
    os.replace(part, path)
    return path


def plot_activations(result: TrackingResult, path: Path, predefined: dict[str, float] | None = None,
                     predefined_time: np.ndarray | None = None, predefined_levels: np.ndarray | None = None,
                     threshold: float = 0.01, title: str = "") -> Path:
    """Thesis Fig. 3.24 style: predefined activations dashed, estimated solid (controls above threshold)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    shown = [j for j, n in enumerate(result.control_names)
             if result.activations[:, j].max() > threshold or (predefined and n in predefined)]
    fig, ax = plt.subplots(figsize=(7, 4))
    cmap = plt.get_cmap("tab20")
    for k, j in enumerate(shown):
        name = result.control_names[j]
        c = cmap(k % 20)
        ax.plot(result.time, result.activations[:, j], "-", color=c, label=name)
        if predefined_levels is not None and predefined_time is not None:
            ax.plot(predefined_time, predefined_levels[:, j], "--", color=c)
        elif predefined and name in predefined:
            ax.axhline(predefined[name], ls="--", color=c)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("activation")
    compared = predefined_levels is not None or bool(predefined)
    suffix = "predefined (dashed) vs estimated (solid)" if compared else "estimated activations"
    ax.set_title(f"{title}: {suffix}" if title else suffix)
    ax.legend(fontsize=7, ncol=2, loc="upper left")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def plot_errors(result: TrackingResult, path: Path, title: str = "") -> Path:
    """Mean marker error per part over time (mm)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 3.5))
    for p in dict.fromkeys(result.marker_parts):
        ix = [i for i, q in enumerate(result.marker_parts) if q == p]
        ax.plot(result.time, 1e3 * result.errors[:, ix].mean(axis=1), label=p)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("mean marker error (mm)")
    ax.set_title(title or "tracking error")
    ax.legend()
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
