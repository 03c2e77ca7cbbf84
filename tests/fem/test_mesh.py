import numpy as np
import pytest

from pbd_vs_fem.fem.mesh import distorted_square, mesh_shape
from pbd_vs_fem.geometry import ASTMD638, Box, Polygon, Rectangle


def _area(m):
    p, t = m.p, m.t
    a, b, c = p[:, t[0]], p[:, t[1]], p[:, t[2]]
    return 0.5 * ((b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]))


@pytest.mark.parametrize("shape, h", [
    (Rectangle(20, 10), 1.0),
    (ASTMD638("I", scale=30 / 19), 2.0),
    (ASTMD638("IV", scale=2.0), 1.5),
    (ASTMD638("V", scale=4.0), 1.0),
    (Polygon(((0, 0), (48, 44), (48, 60), (0, 44))), 3.0),
])
def test_meshes_fit_the_shape(shape, h):
    sm = mesh_shape(shape, h)
    m = sm.mesh
    area = _area(m)
    assert np.all(area > 0)  # counter-clockwise, valid
    assert area.sum() == pytest.approx(shape.area, rel=2e-3)
    bnd = m.boundary_nodes()
    assert np.all(shape.contains(m.p[:, bnd].T, tol=1e-7))  # boundary vertices on the boundary
    edges = m.p[:, m.facets]
    assert np.max(np.linalg.norm(edges[:, 0] - edges[:, 1], axis=0)) < 1.5 * h


def test_mesh_size_controls_resolution():
    s = ASTMD638("I", scale=30 / 19)
    assert mesh_shape(s, 1.5).mesh.nelements > 3 * mesh_shape(s, 3.0).mesh.nelements


def test_mesh_conforms_to_and_tags_leader_regions():
    s = ASTMD638("I", scale=30 / 19)
    gl, gr = s.grips()
    m = mesh_shape(s, 2.5, {"left": gl, "right": gr}).mesh
    x = m.p[0, m.t]
    g = gl.xmax
    # no triangle straddles either grip line
    assert not np.any((x.min(axis=0) < g - 1e-9) & (x.max(axis=0) > g + 1e-9))
    assert not np.any((x.min(axis=0) < gr.xmin - 1e-9) & (x.max(axis=0) > gr.xmin + 1e-9))
    assert np.sum(_area(m)[m.subdomains["left"]]) == pytest.approx(g * s.dim("W0"), rel=1e-12)
    assert set(m.boundaries) == {"left", "right", "boundary"}


def test_interior_box_edges_are_embedded():
    box = Box(xmin=3.0, xmax=7.0, ymin=2.0, ymax=4.0)  # wholly inside
    m = mesh_shape(Rectangle(10, 6), 1.0, {"inner": box}).mesh
    assert np.sum(_area(m)[m.subdomains["inner"]]) == pytest.approx(8.0, rel=1e-12)


def test_distorted_square_keeps_boundary_straight():
    n, amp, L = 5, 0.3, 2.0
    m = distorted_square(n, amplitude=amp, L=L)
    ref = distorted_square(n, amplitude=0.0, L=L)  # the tensor mesh it distorts
    bnd = m.boundary_nodes()
    assert len(bnd) == 4 * n
    # the boundary vertices stay where the tensor mesh has them, on the edges
    np.testing.assert_array_equal(m.p[:, bnd], ref.p[:, bnd])
    b = m.p[:, bnd]
    assert np.all(np.isclose(b[0], 0) | np.isclose(b[0], L) | np.isclose(b[1], 0) | np.isclose(b[1], L))
    # the interior ones move, by at most amplitude * L / n per component
    move = np.abs(m.p[:, m.interior_nodes()] - ref.p[:, m.interior_nodes()])
    assert move.max() <= amp * L / n and move.min(axis=0).max() > 0.1 * amp * L / n
    # and no triangle inverts (the tensor mesh mixes orientations): the square stays whole
    assert np.all(np.sign(_area(m)) == np.sign(_area(ref)))
    assert np.abs(_area(m)).sum() == pytest.approx(L * L, rel=1e-12)


@pytest.mark.parametrize("h", [0, -1.0, float("nan"), "1", 1e-6])
def test_bad_mesh_size(h):
    with pytest.raises(ValueError, match="h"):
        mesh_shape(Rectangle(10, 5), h)
