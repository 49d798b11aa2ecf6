"""Attainable wrench zonotope: facets, vertices, volume and signed distance, cross-checked.

Independent routes: scipy.spatial.ConvexHull of all 2^N sign combinations
(inside distances from its facet equations, vertices, volume) and
scipy.optimize.lsq_linear (bounded least squares) for distances outside the
enumeration route.  The code's own route for many generators (lsq_linear too)
is checked against the exact enumeration and against the optimality condition
of a projection (membership by linear program, support function).
"""

from __future__ import annotations

from itertools import product

import numpy as np
import pytest
from scipy.optimize import linprog, lsq_linear
from scipy.spatial import ConvexHull

from ionocraft.analysis import wrench_set
from ionocraft.analysis.wrench_set import (
    ACAI_AXES,
    Zonotope,
    attainable_wrench_set,
    axis_indices,
    enumeration_size,
    zonotope_from_limits,
)
from ionocraft.errors import ParameterError, VehicleError
from ionocraft.model.vehicle import load_vehicle


def all_sign_points(z):
    n = z.n_generators
    signs = np.array(list(product((-1.0, 1.0), repeat=n)))
    return z.center + signs @ z.generators.T


def hull_inside_distance(hull, points):
    """Distance to the boundary from the hull's facet equations (positive inside)."""
    eq = hull.equations                      # normal . x + offset <= 0 inside, unit normals
    return -(points @ eq[:, :-1].T + eq[:, -1]).max(axis=1)


def lsq_distance(z, p):
    res = lsq_linear(z.generators, p - z.center, bounds=(-1.0, 1.0), method="bvls", tol=1e-15)
    return float(np.linalg.norm(z.generators @ res.x - (p - z.center)))


CASES = [(2, 3), (3, 3), (3, 5), (4, 4), (4, 6), (4, 7), (5, 6)]


@pytest.mark.parametrize("d, n", CASES)
def test_signed_distance_matches_hull_and_bounded_least_squares(d, n):
    rng = np.random.default_rng(100 * d + n)
    z = Zonotope(rng.normal(size=d), rng.normal(size=(d, n)))
    hull = ConvexHull(all_sign_points(z))
    # c + lam (x - c) with x a sign combination: inside for lam < 1, mostly outside beyond
    signs = rng.choice([-1.0, 1.0], size=(150, n))
    lam = rng.uniform(0.0, 1.8, size=(150, 1))
    points = z.center + lam * (signs @ z.generators.T) + 0.05 * rng.normal(size=(150, d))
    inside = hull_inside_distance(hull, points)
    outside = np.array([lsq_distance(z, p) for p in points])
    expected = np.where(inside > 0, inside, -outside)
    got = z.signed_distance(points)
    assert np.sum(inside > 0) > 10 and np.sum(inside < 0) > 10      # both kinds exercised
    np.testing.assert_allclose(got, expected, atol=1e-12 * np.abs(z.generators).sum())


@pytest.mark.parametrize("d, n", CASES)
def test_vertices_and_volume_match_hull(d, n):
    rng = np.random.default_rng(7 * d + n)
    z = Zonotope(rng.normal(size=d), rng.normal(size=(d, n)))
    hull = ConvexHull(all_sign_points(z))
    verts = z.vertices()
    expected = hull.points[hull.vertices]
    assert len(verts) == len(expected)
    # every hull vertex is one of ours
    dist = np.linalg.norm(expected[:, None, :] - verts[None, :, :], axis=-1).min(axis=1)
    assert dist.max() < 1e-10
    assert np.isclose(float(z.volume()), hull.volume, rtol=1e-10)


def test_points_on_the_boundary_have_distance_zero():
    rng = np.random.default_rng(3)
    z = Zonotope(rng.normal(size=4), rng.normal(size=(4, 6)))
    hull = ConvexHull(all_sign_points(z))
    on_vertices = hull.points[hull.vertices]
    facet_points = np.array([hull.points[s].mean(axis=0) for s in hull.simplices[:40]])
    np.testing.assert_allclose(z.signed_distance(on_vertices), 0.0, atol=1e-12)
    np.testing.assert_allclose(z.signed_distance(facet_points), 0.0, atol=1e-12)


def test_facets_are_the_hull_facets():
    rng = np.random.default_rng(11)
    z = Zonotope(rng.normal(size=3), rng.normal(size=(3, 5)))
    normals, offsets = z.facets()
    hull = ConvexHull(all_sign_points(z))
    # distinct hull facet planes (triangulated facets repeat)
    planes = np.unique(np.round(hull.equations, 9), axis=0)
    assert len(normals) == len(planes) == 2 * 10          # a 3D zonotope with 5 generic generators: 2 C(5,2)
    for eq in planes:
        match = np.abs(normals - eq[:3]).max(axis=1) < 1e-8
        assert np.any(match) and np.isclose(offsets[match][0], -eq[3], atol=1e-8)


def test_parallel_and_zero_generators():
    rng = np.random.default_rng(5)
    g = rng.normal(size=(3, 3))
    g = np.column_stack([g, 0.5 * g[:, 0], -2.0 * g[:, 1], np.zeros(3)])    # parallel and zero columns
    z = Zonotope(np.zeros(3), g)
    merged = Zonotope(np.zeros(3), np.column_stack([1.5 * g[:, 0], 3.0 * g[:, 1], g[:, 2]]))
    points = 2.0 * rng.normal(size=(100, 3))
    np.testing.assert_allclose(z.signed_distance(points), merged.signed_distance(points), atol=1e-12)
    hull = ConvexHull(all_sign_points(z))
    inside = hull_inside_distance(hull, points)
    got = z.signed_distance(points)
    np.testing.assert_allclose(got[inside > 0], inside[inside > 0], atol=1e-12)
    assert len(z.vertices()) == len(hull.vertices)
    assert np.isclose(float(z.volume()), hull.volume, rtol=1e-10)


def test_rank_deficient_zonotope_has_no_interior():
    rng = np.random.default_rng(9)
    basis = rng.normal(size=(3, 2))
    z = Zonotope(np.ones(3), basis @ rng.normal(size=(2, 4)))     # a planar zonotope in R^3
    assert int(z.rank()) == 2 and not bool(z.full_dimensional())
    inside_plane = z.center + rng.uniform(-0.5, 0.5, size=(20, 4)) @ z.generators.T
    np.testing.assert_allclose(z.signed_distance(inside_plane), 0.0, atol=1e-12)
    off = z.center + 2 * rng.normal(size=(30, 3))
    expected = -np.array([lsq_distance(z, p) for p in off])
    np.testing.assert_allclose(z.signed_distance(off), expected, atol=1e-12)
    assert np.all(z.signed_distance(off) < 0)
    assert float(z.volume()) < 1e-12
    # vertices of the planar zonotope: its 2D hull in the plane
    verts = z.vertices()
    coords = (verts - z.center) @ np.linalg.qr(basis)[0]
    assert len(verts) == len(ConvexHull(coords).vertices) == 8


def test_segment_in_a_higher_space_and_an_interval():
    seg = Zonotope([0.0, 0.0], [[1.0], [1.0]])
    assert float(seg.signed_distance([0.5, 0.5])) == 0.0
    assert np.isclose(float(seg.signed_distance([0.0, 1.0])), -np.sqrt(0.5))
    interval = zonotope_from_limits([[2.0, 1.0]], [0.0, 0.0], [1.0, 1.0])     # [0, 3] on a line
    np.testing.assert_allclose(interval.signed_distance([[1.0], [2.5], [-1.0], [3.0]]), [1.0, 0.5, -1.0, 0.0])
    assert float(interval.volume()) == 3.0


def assert_nearest(z, points, nearest):
    """Optimality of a projection, independent of how it was found.

    q is the nearest point of the convex set Z to p exactly when q is in Z (a linear program finds
    ``-1 <= s <= 1`` with ``c + G s = q``) and Z lies behind the plane through q normal to
    ``w = p - q``: the support function ``h_Z(w) = w . c + |G^T w|_1`` equals ``w . q``.
    """
    g, c = z.generators, z.center
    scale = np.abs(g).sum() + np.abs(c).sum()
    for p, q in zip(points, nearest):
        lp = linprog(np.zeros(g.shape[1]), A_eq=g, b_eq=q - c, bounds=(-1.0, 1.0), method="highs")
        assert lp.status == 0, lp.message
        w = p - q
        support = w @ c + np.abs(g.T @ w).sum()
        assert abs(support - w @ q) <= 1e-10 * scale * max(1.0, np.linalg.norm(w))


def test_least_squares_route_matches_enumeration_and_optimality(monkeypatch):
    rng = np.random.default_rng(21)
    z = Zonotope(rng.normal(size=4), rng.normal(size=(4, 6)))
    points = z.center + 4 * rng.normal(size=(40, 4))
    near_enum, dist_enum = z.project(points)
    monkeypatch.setattr(wrench_set, "_ENUMERATION_LIMIT", 0)
    near_lsq, dist_lsq = z.project(points)
    assert np.all(dist_enum > 0)
    np.testing.assert_allclose(dist_lsq, dist_enum, atol=1e-12)
    np.testing.assert_allclose(near_lsq, near_enum, atol=1e-8)
    assert_nearest(z, points, near_lsq)


def test_many_generators_use_least_squares_and_stay_exact(monkeypatch):
    rng = np.random.default_rng(4)
    z = Zonotope(rng.normal(size=4), rng.normal(size=(4, 12)))
    assert enumeration_size(12, 4) > wrench_set._ENUMERATION_LIMIT
    points = z.center + 12 * rng.normal(size=(15, 4))
    got = z.signed_distance(points)
    near, dist = z.project(points)
    assert_nearest(z, points, near)
    monkeypatch.setattr(wrench_set, "_ENUMERATION_LIMIT", 10 ** 9)     # the exact enumeration, as reference
    _, expected = z.project(points)
    outside = expected > 0
    assert outside.sum() >= 10
    np.testing.assert_allclose(dist, expected, atol=1e-11)
    np.testing.assert_allclose(got[outside], -expected[outside], atol=1e-11)


def test_batched_equals_single():
    rng = np.random.default_rng(8)
    centers = rng.normal(size=(5, 4))
    gens = rng.normal(size=(5, 4, 5))
    points = rng.normal(size=(5, 4)) * 3
    batch = Zonotope(centers, gens)
    got = batch.signed_distance(points)
    single = [float(Zonotope(centers[i], gens[i]).signed_distance(points[i])) for i in range(5)]
    np.testing.assert_allclose(got, single, atol=1e-14)
    np.testing.assert_allclose(batch.volume(), [float(Zonotope(centers[i], gens[i]).volume()) for i in range(5)])
    assert got.shape == (5,)


def test_quadcopter_attainable_set_is_the_hull_of_its_wrenches():
    v = load_vehicle("paper-quadcopter")
    z = attainable_wrench_set(v)
    assert z.axes == ACAI_AXES and z.units == ("N", "N m", "N m", "N m")
    alloc = v.allocation_matrix()[[2, 3, 4, 5]]
    corners = np.array(list(product(*[(lo, hi) for lo, hi in v.thrust_limits])))
    hull = ConvexHull(corners @ alloc.T)
    assert np.isclose(float(z.volume()), hull.volume, rtol=1e-9)
    rng = np.random.default_rng(0)
    points = z.center + (rng.uniform(-1, 1, size=(200, 4)) * np.abs(z.generators).sum(axis=1))
    inside = hull_inside_distance(hull, points)
    got = z.signed_distance(points)
    np.testing.assert_allclose(got[inside > 0], inside[inside > 0], rtol=1e-8, atol=1e-14)


def test_micro_vehicle_scales_are_handled():
    """EHDAV at a tiny tilt: yaw torques 1e-12 N m next to 1e-4 N of thrust."""
    v = load_vehicle("paper-ehdav", {"alpha": 1e-6})
    z = attainable_wrench_set(v)
    assert bool(z.full_dimensional())
    hover = np.array([v.weight, 0, 0, 0])
    margin = float(z.relative_signed_distance(hover))
    assert margin > 0.1
    assert float(z.signed_distance(hover)) > 0


def test_bad_input():
    with pytest.raises(ParameterError, match="unknown wrench axis"):
        axis_indices(["force_q"])
    with pytest.raises(ParameterError, match="twice"):
        axis_indices(["force_z", "force_z"])
    with pytest.raises(ParameterError, match="finite thrust limits"):
        zonotope_from_limits(np.eye(2), [0, 0], [1, np.inf])
    with pytest.raises(ParameterError, match="above the upper"):
        zonotope_from_limits(np.eye(2), [0, 2], [1, 1])
    with pytest.raises(ParameterError, match="coordinates"):
        Zonotope(np.zeros(2), np.eye(2)).signed_distance([1.0, 2.0, 3.0])
    hexa = load_vehicle("paper-quadcopter")
    from dataclasses import replace
    unbounded = hexa.with_thrusters([replace(t, max_thrust=np.inf) for t in hexa.thrusters])
    with pytest.raises(VehicleError, match="no finite max_thrust"):
        attainable_wrench_set(unbounded)


def test_any_axis_subset():
    v = load_vehicle("examples/hexacopter.toml")
    z6 = attainable_wrench_set(v, axes=("force_x", "force_y", "force_z", "torque_roll_x", "torque_pitch_y",
                                        "torque_yaw_z"))
    assert z6.dimension == 6 and int(z6.rank()) == 4          # a flat hexacopter makes no side force
    assert float(z6.signed_distance([0, 0, v.weight, 0, 0, 0])) == 0.0
    z2 = attainable_wrench_set(v, axes=("force_z", "torque_yaw_z"))
    assert z2.dimension == 2 and float(z2.signed_distance([v.weight, 0.0])) > 0


# --------------------------------------------------------------------------- fast paths against the reference routes

def test_generator_rank_certificate_matches_the_svd_rule():
    rng = np.random.default_rng(31)
    mats = []
    for d, n in ((4, 4), (4, 6), (3, 5), (4, 3)):
        for smallest in 10.0 ** np.arange(-16.0, 1.0, 2.0):
            for _ in range(4):
                g = rng.normal(size=(d, n))
                u, s, vt = np.linalg.svd(g, full_matrices=False)
                s[-1] = smallest * s[0]
                g = (u * s) @ vt
                mats.append(np.pad(g, ((0, 4 - d), (0, 7 - n))))
    g = np.stack(mats)
    g[::5, 1] = 0.0                                     # a zero row
    s = np.linalg.svd(g, compute_uv=False)
    want = np.sum(s > 1e-11 * s[:, :1], axis=1)
    assert np.array_equal(wrench_set._generator_rank(g), want)
    assert len(set(want.tolist())) > 2


def test_vertex_projection_is_the_exact_projection_where_it_applies():
    """The vertex of the signs, where its optimality conditions hold, is what enumeration finds."""
    rng = np.random.default_rng(32)
    b, d, n = 400, 4, 5
    g = rng.normal(size=(b, d, n)) * 10.0 ** rng.uniform(-3, 0, (b, d, 1))
    c = rng.normal(size=(b, d))
    direction = rng.normal(size=(b, d))
    p = c + direction * rng.uniform(0.1, 30, (b, 1)) * np.abs(g).sum(axis=(1, 2))[:, None]
    nearest, done = wrench_set._project_vertex(g, c, p)
    assert 0.1 * b < done.sum() < b
    exact = wrench_set._project_enumerate(g, c, p)
    dist = np.linalg.norm(p - nearest, axis=1)
    ref = np.linalg.norm(p - exact, axis=1)
    np.testing.assert_allclose(dist[done], ref[done], rtol=1e-12)
    # points inside are never taken for a vertex
    inside = c + np.einsum("bdn,bn->bd", g, rng.uniform(-0.9, 0.9, (b, n)))
    assert not wrench_set._project_vertex(g, c, inside)[1].any()
    # and project() as a whole is the enumeration
    np.testing.assert_allclose(Zonotope(c, g).project(p)[1], ref, rtol=1e-12)


def test_explicit_cofactor_normals_are_the_determinants():
    rng = np.random.default_rng(33)
    m = rng.normal(size=(50, 3, 4, 3))
    got = wrench_set._cofactor_normals(m)
    want = np.stack([(-1.0) ** i * np.linalg.det(m[..., [r for r in range(4) if r != i], :]) for i in range(4)],
                    axis=-1)
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-14)
    assert np.allclose(np.einsum("...dk,...d->...k", m, got), 0.0, atol=1e-12)
