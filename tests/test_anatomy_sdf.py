"""Distance grids against exact mesh distances, cache behaviour, gradients (query throughput
and build times: ``benchmarks/bench_anatomy.py``)."""

from __future__ import annotations

import numpy as np
import pytest
from anatomy_fixtures import SHIPPED
from tolerances_anatomy import FD_GRADIENT, FD_STEP, FLOAT32, GRID_VS_EXACT

from tacter_ctrl.anatomy import ClearanceField, load_scenario, shipped_scenario
from tacter_ctrl.anatomy.sdf import build_grid, cache_dir, cached_grid


def _sample(grid, structure, rng, n_box=600, n_surf=600):
    """Random points in the grid box plus points within +-2 mm of the surface."""
    box = rng.uniform(grid.origin, grid.upper, (n_box, 3))
    s = structure.mesh.sample(n_surf, seed=int(rng.integers(1 << 30)))
    near = s + rng.normal(0.0, 1e-3, s.shape)
    pts = np.vstack([box, near])
    return pts[grid.contains(pts)]


@pytest.mark.parametrize("name", SHIPPED)
def test_grid_matches_exact_for_every_structure(shipped_fields, name):
    field = shipped_fields[name]
    rng = np.random.default_rng(7)
    checked = 0
    for s in field.scenario.structures:
        grid = field.grids[s.name]
        if grid is None:
            continue
        pts = _sample(grid, s, rng)
        g = grid.interpolate(pts)
        ex = field.distance(s.name, pts, exact=True)
        inband = np.abs(ex) < grid.band - GRID_VS_EXACT
        err = np.abs(g[inband] - ex[inband])
        assert err.max() <= GRID_VS_EXACT + FLOAT32, (s.name, err.max())
        clear = np.abs(ex) > GRID_VS_EXACT
        assert np.all(np.sign(g[clear]) == np.sign(ex[clear])), s.name
        far = ~inband
        assert np.all(g[far] * np.sign(ex[far]) >= grid.band - GRID_VS_EXACT - FLOAT32), s.name
        checked += 1
    assert checked >= 12


def test_sign_convention_free_space_positive_inside(shipped_fields):
    field = shipped_fields["typical"]
    sc = field.scenario
    centre = sc.structure("nasal_cavity").mesh.bounds.mean(0)
    assert field.distance("nasal_cavity", centre[None])[0] > 0
    pit = sc.structure("pituitary").mesh.bounds.mean(0)
    assert field.distance("pituitary", pit[None])[0] < 0       # inside a solid: negative
    assert field.distance("pituitary", centre[None])[0] > 0    # far outside: positive


def test_cache_hit_and_env_override(tmp_path, monkeypatch):
    sc = load_scenario(shipped_scenario("typical"))
    s = sc.structure("pituitary")
    lo, hi = s.bounds[0] - 2e-3, s.bounds[1] + 2e-3
    monkeypatch.setenv("TACTER_CACHE_DIR", str(tmp_path / "c"))
    assert cache_dir() == tmp_path / "c" / "sdf"
    g1, hit1 = cached_grid(s.name, s.vertices, s.faces, s.content_hash, lo, hi,
                           positive_inside=False)
    g2, hit2 = cached_grid(s.name, s.vertices, s.faces, s.content_hash, lo, hi,
                           positive_inside=False)
    assert (hit1, hit2) == (False, True)
    assert len(list((tmp_path / "c" / "sdf").glob("*.npz"))) == 1
    np.testing.assert_array_equal(g1.values, g2.values)
    # a different mesh (content hash) is a different entry
    v2 = s.vertices * 1.01
    _, hit3 = cached_grid(s.name, v2, s.faces, "other-hash", lo, hi, positive_inside=False)
    assert not hit3


def test_gradient_matches_finite_differences(shipped_fields):
    field = shipped_fields["typical"]
    rng = np.random.default_rng(3)
    grid = field.grids["middle_turbinate"]
    # points at cell centres (away from faces where the trilinear gradient jumps)
    idx = rng.integers(0, np.array(grid.shape) - 1, (200, 3))
    pts = grid.origin + (idx + 0.5) * grid.spacing
    _, g = grid.interpolate(pts, gradient=True)
    fd = np.stack([(grid.interpolate(pts + FD_STEP * e) - grid.interpolate(pts - FD_STEP * e))
                   / (2 * FD_STEP) for e in np.eye(3)], axis=1)
    np.testing.assert_allclose(g, fd, atol=FD_GRADIENT)
    # near the surface the gradient is a unit normal
    s = field.scenario.structure("middle_turbinate")
    near = s.mesh.sample(100, seed=1) + 0.0
    near = near + s.mesh.face_normals[s.mesh.nearest.on_surface(near)[2]] * 1.0e-3
    _, gn = field.distance(s.name, near, gradient=True)
    assert np.all(np.abs(np.linalg.norm(gn, axis=1) - 1.0) < 0.1)


def test_outside_grid_saturates_or_falls_back_exact(shipped_fields):
    field = shipped_fields["typical"]
    sc = field.scenario
    # basilar artery has no grid (outside the clearance region): points near it go exact
    assert field.grids["basilar_artery"] is None
    b = sc.structure("basilar_artery")
    p = b.mesh.bounds.mean(0) + np.array([0.0, 4e-3, 0.0])
    d = field.distance("basilar_artery", p[None])[0]
    ex = field.distance("basilar_artery", p[None], exact=True)[0]
    assert d == pytest.approx(ex, abs=1e-9)
    far = sc.entry.point[None]
    assert field.distance("basilar_artery", far)[0] == pytest.approx(field.band)


def test_build_grid_small_sphere_analytic():
    import trimesh

    m = trimesh.creation.icosphere(subdivisions=4, radius=5e-3)
    g = build_grid("ball", m.vertices, m.faces, [-8e-3] * 3, [8e-3] * 3, positive_inside=False,
                   spacing=0.25e-3, band=2e-3)
    pts = np.random.default_rng(0).uniform(-7e-3, 7e-3, (2000, 3))
    r = np.linalg.norm(pts, axis=1)
    analytic = np.clip(r - 5e-3, -2e-3, 2e-3)
    # icosphere (subdiv 4) deviates from the sphere by < 0.02 mm
    assert np.max(np.abs(g.interpolate(pts) - analytic)) < GRID_VS_EXACT + 2e-5


def test_field_build_respects_spacing_and_exposes_arrays(shipped_fields):
    field = shipped_fields["narrow"]
    for g in field.grids.values():
        if g is None:
            continue
        assert g.spacing <= 0.25e-3
        ax = g.axes
        assert [len(a) for a in ax] == list(g.values.shape)
        assert np.allclose([a[0] for a in ax], g.origin)
        assert g.values.dtype == np.float32


def test_field_roles_filter(tmp_path):
    sc = load_scenario(shipped_scenario("typical"))
    f = ClearanceField.build(sc, cache=tmp_path, roles=("critical",))
    assert f.grids["nasal_cavity"] is None and f.grids["pituitary"] is not None


def test_inside_mesh_on_lines_through_vertices_and_edges():
    """The one point-in-mesh rule against the analytic box, with points on lines through the
    box's vertices and edges (where ray casting double-counts) and on both sides of faces."""
    import trimesh

    from tacter_ctrl.anatomy.sdf import inside_mesh

    m = trimesh.creation.box(extents=(2.0, 2.0, 2.0))       # [-1, 1]^3
    ticks = np.array([-1.5, -1.0 + 1e-6, -0.5, 0.0, 0.5, 1.0 - 1e-6, 1.5])
    pts = np.stack(np.meshgrid(ticks, ticks, ticks, indexing="ij"), -1).reshape(-1, 3)
    expect = np.all(np.abs(pts) < 1.0, axis=1)
    got = inside_mesh(m.vertices, m.faces, pts)
    np.testing.assert_array_equal(got, expect)
    with pytest.raises(ValueError, match=r"\(n, 3\)"):
        inside_mesh(m.vertices, m.faces, np.zeros(3))
