"""Point evaluation: exact on fields of the space, clear outside the body."""

import numpy as np
import pytest
import skfem

from pbd_vs_fem.fem.assembly import make_space
from pbd_vs_fem.fem.interpolate import PointLocator, scalar_matrix, vector_matrix
from pbd_vs_fem.fem.mesh import mesh_shape
from pbd_vs_fem.geometry import ASTMD638


@pytest.fixture(scope="module")
def astm_mesh():
    return mesh_shape(ASTMD638("I", scale=30 / 19), 3.0)


def _points_inside(shape, n, seed=0):
    rng = np.random.default_rng(seed)
    x0, y0, x1, y1 = shape.bounds
    p = np.column_stack([rng.uniform(x0, x1, 4 * n), rng.uniform(y0, y1, 4 * n)])
    return p[shape.contains(p)][:n]


@pytest.mark.parametrize("order", [1, 2])
def test_interpolation_exact_on_own_space(astm_mesh, order):
    m = astm_mesh.mesh
    space = make_space(m, order)
    shape = ASTMD638("I", scale=30 / 19)
    pts = _points_inside(shape, 300)
    u = np.random.default_rng(1).normal(size=space.n_dofs)
    V = vector_matrix(space.scalar, PointLocator(m), pts, tol=astm_mesh.deviation + 1e-9)
    ref = space.vector.probes(pts.T) @ u  # scikit-fem's own evaluation (small point set)
    got = (V @ u).reshape(-1, 2)
    assert np.max(np.abs(got - ref.reshape(2, -1).T)) < 1e-12


@pytest.mark.parametrize("order", [1, 2])
def test_interpolation_reproduces_polynomials_of_the_degree(astm_mesh, order):
    m = astm_mesh.mesh
    b = skfem.Basis(m, skfem.ElementTriP1() if order == 1 else skfem.ElementTriP2())
    f = (lambda x, y: 2 * x - 3 * y + 1) if order == 1 else (lambda x, y: x * x - 3 * x * y + 0.5 * y * y + x)
    pts = _points_inside(ASTMD638("I", scale=30 / 19), 20000, seed=2)
    S = scalar_matrix(b, PointLocator(m), pts, tol=1.0)
    exact = f(pts[:, 0], pts[:, 1])
    assert np.max(np.abs(S @ f(*b.doflocs) - exact)) < 1e-9 * np.max(np.abs(exact))


def test_outside_points_raise_or_snap(astm_mesh):
    m = astm_mesh.mesh
    space = make_space(m, 1)
    loc = PointLocator(m)
    pts = np.array([[100.0, 15.0], [-2.0, 5.0], [50.0, 40.0]])
    with pytest.raises(ValueError, match=r"2 of 3 points lie outside the body \(largest distance 10,"):
        vector_matrix(space.scalar, loc, pts, tol=1e-6)
    u = space.doflocs[:, 0]  # the field u = (x, x)
    got = (vector_matrix(space.scalar, loc, pts, outside="nearest") @ u).reshape(-1, 2)
    assert np.allclose(got[:, 0], [100.0, 0.0, 50.0])  # (-2, 5) snaps to x = 0
    with pytest.raises(ValueError, match="accepted: raise, nearest"):
        vector_matrix(space.scalar, loc, pts, outside="extrapolate")


def test_points_on_curved_boundary_are_within_default_tolerance(astm_mesh):
    shape = ASTMD638("I", scale=30 / 19)
    pts = shape.polygon()  # points on the true boundary, arcs included
    loc = PointLocator(astm_mesh.mesh)
    space = make_space(astm_mesh.mesh, 2)
    V = vector_matrix(space.scalar, loc, pts, tol=astm_mesh.deviation + 1e-9)
    # the field u = (x, 2y + 1) at points on the true arcs: exact on the mesh,
    # and off it by at most the boundary's deviation times the gradient
    x, y = space.doflocs[:, 0], space.doflocs[:, 1]
    u = np.where(np.arange(space.n_dofs) % 2 == 0, x, 2 * y + 1)
    got = (V @ u).reshape(-1, 2)
    exact = np.column_stack([pts[:, 0], 2 * pts[:, 1] + 1])
    assert np.max(np.abs(got - exact)) <= 2 * astm_mesh.deviation + 1e-9
    # and beyond that tolerance the same points are refused
    if astm_mesh.deviation > 0:
        far = pts + np.array([0.0, 1.0]) * 10 * astm_mesh.deviation * np.sign(pts[:, 1] - 15.0)[:, None]
        with pytest.raises(ValueError, match="outside the body"):
            vector_matrix(space.scalar, loc, far[np.abs(pts[:, 1] - 15.0) > 5.0], tol=astm_mesh.deviation + 1e-9)


def _holds(mesh, tri, pts, tol=1e-9):
    p, t = mesh.p, mesh.t[:, tri]
    a, b, c = p[:, t[0]].T, p[:, t[1]].T, p[:, t[2]].T
    det = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (c[:, 0] - a[:, 0]) * (b[:, 1] - a[:, 1])
    l1 = ((pts[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (c[:, 0] - a[:, 0]) * (pts[:, 1] - a[:, 1])) / det
    l2 = ((b[:, 0] - a[:, 0]) * (pts[:, 1] - a[:, 1]) - (pts[:, 0] - a[:, 0]) * (b[:, 1] - a[:, 1])) / det
    return (l1 >= -tol) & (l2 >= -tol) & (1 - l1 - l2 >= -tol)


def test_the_locator_finds_what_matplotlibs_trifinder_finds(astm_mesh):
    """Inside: a triangle holding the point (the same one as matplotlib's
    trapezoid map but on shared edges); outside: -1 for both. Vertices and
    edge midpoints, the boundary's included, are all held (matplotlib
    leaves some boundary points out)."""
    from matplotlib.tri import Triangulation

    m = astm_mesh.mesh
    x0, y0 = m.p.min(axis=1) - 3.0
    x1, y1 = m.p.max(axis=1) + 3.0
    rng = np.random.default_rng(5)
    pts = np.column_stack([rng.uniform(x0, x1, 20000), rng.uniform(y0, y1, 20000)])
    loc = PointLocator(m)
    loc._build()
    got = loc._find(pts)
    ref = np.asarray(Triangulation(m.p[0], m.p[1], m.t.T).get_trifinder()(pts[:, 0], pts[:, 1]))
    assert np.array_equal(got < 0, ref < 0)
    assert (got >= 0).sum() > 10000
    assert _holds(m, got[got >= 0], pts[got >= 0]).all()
    on = np.vstack([m.p.T, m.p[:, m.facets].mean(axis=1).T])  # vertices and edge midpoints
    held = loc._find(on)
    assert (held >= 0).all() and _holds(m, held, on).all()


def test_a_point_far_from_the_nearest_centroids_is_still_found():
    """A strongly graded mesh: one long sliver beside a fan of tiny
    triangles, so that a point inside the sliver has more than 64 nearer
    centroids; the boundary test keeps it inside and the full search finds
    it."""
    n = 200
    fan = np.column_stack([np.linspace(0.0, 1.0, n), np.zeros(n)])  # bottom edge, many vertices
    apex = np.array([[0.5, 1e-3]])
    top = np.array([[0.5, 1.0]])
    p = np.vstack([fan, apex, top])
    ia, it = n, n + 1
    tris = [[i, i + 1, ia] for i in range(n - 1)]  # the tiny fan under the apex
    tris += [[0, ia, it], [ia, n - 1, it]]  # two large triangles above it
    m = skfem.MeshTri(p.T, np.array(tris).T)
    loc = PointLocator(m)
    q = np.array([[0.05, 0.002], [0.95, 0.002], [0.5, 0.9], [0.5, 5e-4], [2.0, 0.5], [0.05, -0.001]])
    loc._build()
    _, near = loc._centroids.query(q[:2], k=64)
    assert not np.isin(near, [n - 1, n]).any()  # the first two: their triangle is not among the 64 nearest
    tri = loc._find(q)
    assert (tri[-2:] == -1).all() and (tri[:4] >= 0).all()
    assert _holds(m, tri[:4], q[:4]).all() and set(tri[:2]) == {n - 1, n}
