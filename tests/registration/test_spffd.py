import numpy as np

from converter.registration.meshes import Component, TriangleSurface
from converter.registration.pipeline import establish_pairs
from converter.registration.establishment import EstablishmentConfig
from converter.registration.shapes import box_surface, hex_block, sphere_surface
from converter.registration.spffd import FfdConfig, diffeomorphic_config, transfer


def _scene():
    vb, fb = box_surface((0.04, 0.04, 0.04), (4, 4, 4), (-0.02, -0.02, 0.0))
    vs, fs = sphere_surface(0.025, (0.0, 0.0, 0.02), 2)
    hn, hh = hex_block((0.03, 0.03, 0.01), (3, 3, 1), (-0.015, -0.015, -0.015))
    return [Component("box", vb, triangles=fb, target=TriangleSurface(vs, fs)), Component("block", hn, cells={"hex": hh})]


def _sphere_misfit(points) -> float:
    """Mean distance (m) of points to the target sphere of :func:`_scene` (centre (0, 0, 0.02), r 25 mm)."""
    return float(np.abs(np.linalg.norm(points - [0, 0, 0.02], axis=1) - 0.025).mean())


def test_spffd_reduces_error_and_keeps_lattice_injective():
    comps = _scene()
    est = establish_pairs(comps, EstablishmentConfig(w_start=0.1, w_step=0.04))
    for cfg in (FfdConfig(max_levels=2, max_iterations=8), diffeomorphic_config(max_levels=2, max_iterations=6)):
        res = transfer(comps, est.pairs, cfg)
        assert all(lv.min_jacobian > 0 for lv in res.levels)
        assert _sphere_misfit(res.positions["box"]) < 0.5 * _sphere_misfit(comps[0].nodes)


def test_composite_finest_levels_with_scalar_preconditioner_and_quality():
    from converter.registration.quality_control import QualityControlConfig

    comps = _scene()
    est = establish_pairs(comps, EstablishmentConfig(w_start=0.1, w_step=0.04))
    cfg = FfdConfig(max_levels=2, max_iterations=14, level_iterations=3, repeat_finest=True, preconditioner="scalar",
                    pcg_iterations=6, quality=QualityControlConfig(weight=0.5))
    res = transfer(comps, est.pairs, cfg)
    assert len(res.levels) > cfg.max_levels  # the finest lattice is re-fitted (composite FFD)
    finest = [lv.spacing for lv in res.levels[1:]]
    assert max(finest) < 1.2 * min(finest) and res.levels[0].spacing > 1.5 * finest[0]
    assert all(lv.min_jacobian > 0 and lv.max_displacement_ratio <= cfg.bound_ratio + 1e-12 for lv in res.levels)
    assert _sphere_misfit(res.positions["box"]) < 0.5 * _sphere_misfit(comps[0].nodes)


def test_preconditioners_solve_the_same_global_steps():
    from converter.registration.quality_control import QualityControlConfig

    comps = _scene()
    est = establish_pairs(comps, EstablishmentConfig(w_start=0.1, w_step=0.04))
    base = FfdConfig(max_levels=2, max_iterations=5, min_level_iterations=2, quality=QualityControlConfig(weight=0.5))
    runs = {
        kind: transfer(comps, est.pairs, FfdConfig(**{**base.__dict__, "preconditioner": kind, "pcg_iterations": 60, "jacobi_iterations": 400}))
        for kind in ("full", "scalar", "jacobi")
    }
    for kind in ("scalar", "jacobi"):
        for name in ("box", "block"):
            np.testing.assert_allclose(runs[kind].positions[name], runs["full"].positions[name], atol=1e-7)  # CG to rtol 1e-8
        assert [h["level"] for h in runs[kind].history] == [h["level"] for h in runs["full"].history]
