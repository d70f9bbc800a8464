"""Wall time of the registration per stage, level and component on the real tongue case.

Run: ``FRANKMJ_ARTISYNTH_DIR=... python benchmarks/registration.py [--iterations N]``
(goal in issue 4: tongue < 5 s). Same configuration and stop rule as
``frankmj bench-registration real`` (D_mean <= 0.45 mm, no inverted element, eta_min >= 0.15).
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace

import numpy as np

from converter.registration.experiments import ETA_GOAL, REAL_ESTABLISH, REAL_SPFFD, STOP_D_MEAN_MM, tongue_case
from converter.registration.metrics import volume_quality
from converter.registration.pipeline import establish_pairs
from converter.registration.proximity import TriangleMeshIndex
from converter.registration.spffd import transfer


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--iterations", type=int, default=REAL_SPFFD.max_iterations, help="SPFFD iteration cap")
    args = ap.parse_args()
    t0 = time.perf_counter()
    comp, target, t_align = tongue_case()
    t_load = time.perf_counter() - t0 - t_align
    tindex = TriangleMeshIndex(target.vertices, target.faces)
    used = np.unique(comp.surface_triangles)
    assert comp.cells is not None

    def monitor(pos):  # type: ignore[no-untyped-def]
        x = pos[comp.name]
        q = volume_quality(x, comp.cells)
        return {"d_mean_mm": float(tindex.query(x[used]).distance.mean() * 1e3), "eta_min": q.eta_min, "inverted": float(q.inverted or 0)}

    def stop(r):  # type: ignore[no-untyped-def]
        return r["d_mean_mm"] <= STOP_D_MEAN_MM and r["inverted"] == 0 and r["eta_min"] >= ETA_GOAL

    t0 = time.perf_counter()
    est = establish_pairs([comp], REAL_ESTABLISH)
    t_est = time.perf_counter() - t0
    t0 = time.perf_counter()
    res = transfer([comp], est.pairs, replace(REAL_SPFFD, max_iterations=args.iterations), monitor=monitor, stop=stop)
    t_ffd = time.perf_counter() - t0
    last = res.history[-1]
    print(f"load template + target: {t_load:.2f} s")
    print(f"alignment (PCA sign search + trimmed scaled ICP): {t_align:.2f} s")
    print(f"correspondence establishment: {t_est:.2f} s ({len(est.results[comp.name].history)} iterations)")
    print(f"deformation transfer (SPFFD): {t_ffd:.2f} s ({len(res.history)} iterations, stopped={res.stopped}, "
          f"D_mean {last['d_mean_mm']:.3f} mm, eta_min {last['eta_min']:.3f}, inverted {int(last['inverted'])})")
    timings = est.timings
    timings.merge(res.timings)
    print(f"\n{'stage':28s} {'level':>5s} {'component':>10s} {'seconds':>8s}")
    for row in timings.rows():
        print(f"{row['stage']:28s} {row['level']:>5d} {row['component']:>10s} {row['seconds']:8.3f}")
    per_level: dict[int, float] = {}
    for (stage, level, _), sec in timings.seconds.items():
        if stage.startswith("ffd."):
            per_level[level] = per_level.get(level, 0.0) + sec
    print()
    for lv in res.levels:
        print(f"level {lv.level:2d}: spacing {lv.spacing * 1e3:5.2f} mm, cells {lv.cells}, {lv.iterations:2d} iterations, "
              f"{per_level.get(lv.level, 0.0):6.2f} s, max |d|/h {lv.max_displacement_ratio:.3f}, min det {lv.min_jacobian:.3f}")
    print(f"\ntotal (excluding load and alignment): {t_est + t_ffd:.2f} s; with alignment: {t_align + t_est + t_ffd:.2f} s")


if __name__ == "__main__":
    main()
