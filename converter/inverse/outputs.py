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
    """activations.png: one panel per muscle group, left/right sides, predefined dashed
    (:func:`converter.view.plots.plot_activations`; thesis Fig. 3.24 style)."""
    from converter.view.plots import plot_activations as plot

    return plot(path, result.time, result.activations, result.control_names, predefined=predefined,
                predefined_time=predefined_time, predefined_levels=predefined_levels, threshold=threshold, title=title)


def plot_errors(result: TrackingResult, path: Path, title: str = "") -> Path:
    """errors.png: the error per part over time, mean +- sd (:func:`converter.view.plots.plot_errors`)."""
    from converter.view.plots import plot_errors as plot

    return plot(path, result.time, result.errors, result.marker_parts, title=title)
