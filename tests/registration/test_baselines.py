import numpy as np
import pytest

from converter.registration.baselines.mmrep import MmrepConfig, mmrep, repair
from converter.registration.baselines.peers import cpd, cpd_available, nricp
from converter.registration.meshes import Component, TriangleSurface
from converter.registration.pipeline import establish_pairs
from converter.registration.establishment import EstablishmentConfig
from converter.registration.shapes import hex_block, sphere_surface
from converter.quality import mesh_quality
from converter.registration.proximity import TriangleMeshIndex


def _block():
    nodes, hexes = hex_block((0.02, 0.02, 0.02), (3, 3, 3), (-0.01, -0.01, -0.01))
    vs, fs = sphere_surface(0.013, (0.0, 0.0, 0.0), 2)
    return Component("block", nodes, cells={"hex": hexes}, target=TriangleSurface(vs, fs))


def test_mmrep_matches_surface_and_keeps_elements_valid():
    comp = _block()
    est = establish_pairs([comp], EstablishmentConfig(w_start=0.2, w_step=0.05))
    out = mmrep([comp], est.surfaces)["block"]
    used = np.unique(comp.surface_triangles)
    np.testing.assert_allclose(out[used], est.surfaces["block"][used], atol=1e-12)  # matched, nothing to repair
    assert mesh_quality(out, comp.cells).n_inverted == 0


def test_repair_fixes_a_pushed_node_within_the_displacement_cap():
    nodes, hexes = hex_block((0.02, 0.02, 0.02), (2, 2, 2))
    bad = nodes.copy()
    centre = 13  # the interior node of the 2x2x2 block
    bad[centre] += [0.011, 0.0, 0.0]  # past the neighbour plane: inverts elements
    assert mesh_quality(bad, {"hex": hexes}).n_inverted > 0
    cfg = MmrepConfig(max_displacement=0.02)
    fixed, iterations = repair(bad, {"hex": hexes}, cfg)
    assert mesh_quality(fixed, {"hex": hexes}).jr_min >= cfg.jr_min and iterations > 0
    assert np.linalg.norm(fixed - bad, axis=1).max() <= cfg.max_displacement + 1e-12


def test_peers_run_and_move_the_surface_towards_the_target():
    comp = _block()
    tindex = TriangleMeshIndex(comp.target.vertices, comp.target.faces)
    used = np.unique(comp.surface_triangles)
    d0 = tindex.query(comp.nodes[used]).distance.mean()
    x = nricp(comp.nodes, comp.surface_triangles, comp.target)
    assert x.shape == comp.nodes.shape and np.all(np.isfinite(x))
    assert tindex.query(x[used]).distance.mean() < d0
    if cpd_available():
        y = cpd(comp.nodes, comp.surface_triangles, comp.target, samples=300)
        assert tindex.query(y[used]).distance.mean() < d0
    else:
        pytest.skip("pycpd not installed")
