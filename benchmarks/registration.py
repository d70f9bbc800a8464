"""Wall time of the registration per stage, level and component on the real tongue case.

Run: ``FRANKMJ_ARTISYNTH_DIR=... python benchmarks/registration.py`` (goal: tongue < 5 s).
"""

from __future__ import annotations

import time

from converter.registration.experiments import REAL_SPFFD, STOP_D_MEAN_MM, tongue_case
from converter.registration.pipeline import establish_pairs
from converter.registration.proximity import TriangleMeshIndex
from converter.registration.spffd import transfer


def main() -> None:
    t0 = time.perf_counter()
    comp, target = tongue_case()
    t_align = time.perf_counter() - t0
    tindex = TriangleMeshIndex(target.vertices, target.faces)
    import numpy as np

    used = np.unique(comp.surface_triangles)

    def monitor(pos):  # type: ignore[no-untyped-def]
        return {"d_mean_mm": float(tindex.query(pos[comp.name][used]).distance.mean() * 1e3)}

    t0 = time.perf_counter()
    est = establish_pairs([comp])
    t_est = time.perf_counter() - t0
    t0 = time.perf_counter()
    res = transfer([comp], est.pairs, REAL_SPFFD, monitor=monitor, stop=lambda r: r["d_mean_mm"] <= STOP_D_MEAN_MM)
    t_ffd = time.perf_counter() - t0
    print(f"alignment (principal axes + scaled ICP): {t_align:.2f} s")
    print(f"correspondence establishment: {t_est:.2f} s ({len(est.results[comp.name].history)} iterations)")
    print(f"deformation transfer (SPFFD): {t_ffd:.2f} s ({len(res.history)} iterations, final D_mean {res.history[-1]['d_mean_mm']:.3f} mm)")
    print(f"{'stage':28s} {'level':>5s} {'component':>10s} {'seconds':>8s}")
    timings = est.timings
    timings.merge(res.timings)
    for row in timings.rows():
        print(f"{row['stage']:28s} {row['level']:>5d} {row['component']:>10s} {row['seconds']:8.3f}")
    for lv in res.levels:
        print(f"level {lv.level}: spacing {lv.spacing * 1e3:.2f} mm, cells {lv.cells}, {lv.iterations} iterations, "
              f"max |d|/h {lv.max_displacement_ratio:.3f}, min det {lv.min_jacobian:.3f}")
    print(f"total (excluding alignment): {t_est + t_ffd:.2f} s")


if __name__ == "__main__":
    main()
