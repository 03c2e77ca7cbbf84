
import numpy as np
import pytest

from pbd_vs_fem.case import LATTICES, Case, LeaderRegion, Lattice, Neighbours
from pbd_vs_fem.geometry import ASTMD638, Box, Polygon
from pbd_vs_fem.pbd import FRAME, build_model, lattice as lat

from pbd_helpers import tensile


#: Nearest-site distance at a = 1.3 with the default second spacings
#: (b = 1.5 a; oblique b = 1.2 a at 75 degrees): the centred rectangular
#: lattice's half diagonal is shorter than a; the others' is a (the
#: honeycomb's a is its bond length).
SPACING_13 = {"square": 1.3, "rectangular": 1.3, "centred_rectangular": 0.65 * np.hypot(1.0, 1.5), "oblique": 1.3,
              "hexagonal": 1.3, "honeycomb": 1.3}


def test_site_at_origin_and_spacing():
    assert set(SPACING_13) == set(LATTICES)
    for kind in LATTICES:
        g = lat.geometry(Lattice(kind, a=1.3))
        assert np.array_equal(lat.positions(g, np.array([[0, 0, 0]])), [[0.0, 0.0]])
        assert g.spacing == pytest.approx(SPACING_13[kind], rel=1e-12), kind
        # and it is the shortest distance between two sites of a patch
        p = lat.positions(g, lat.window(g, (-5.0, -5.0, 5.0, 5.0)))
        d = np.hypot(*(p[:, None, :] - p[None, :, :]).transpose(2, 0, 1))
        assert d[d > 1e-9].min() == pytest.approx(g.spacing, rel=1e-12), kind


@pytest.mark.parametrize(
    "kind, k, expected",
    [
        ("square", 4, [(1, 0), (0, 1), (-1, 0), (0, -1)]),
        ("square", 5, [(1, 0), (0, 1), (-1, 0), (0, -1), (1, 1)]),
        ("hexagonal", 6, [(1, 0), (0.5, 0.866), (-0.5, 0.866), (-1, 0), (-0.5, -0.866), (0.5, -0.866)]),
        ("centred_rectangular", 5, [(0.5, 0.75), (-0.5, 0.75), (-0.5, -0.75), (0.5, -0.75), (1, 0)]),
        ("honeycomb", 3, [(0, 1), (-0.866, -0.5), (0.866, -0.5)]),
    ],
)
def test_offsets_sorted_by_distance_then_angle(kind, k, expected):
    g = lat.geometry(Lattice(kind))
    off = lat.neighbour_offsets(g, k, False).first[0]
    vec = lat.positions(g, off) - g.basis[0]
    assert np.allclose(vec, expected, atol=1e-3)


def test_honeycomb_basis_sites_have_three_bonds_of_length_a():
    g = lat.geometry(Lattice("honeycomb", a=2.0))
    for b in (0, 1):
        off = lat.neighbour_offsets(g, 3, False).first[b]
        vec = lat.positions(g, off) - g.basis[b]
        assert np.allclose(np.hypot(*vec.T), 2.0)
        assert np.allclose(vec.sum(axis=0), 0.0, atol=1e-12)


def test_second_shell_is_neighbours_of_neighbours_minus_first_shell():
    g = lat.geometry(Lattice("square"))
    off = lat.neighbour_offsets(g, 4, True)
    second = {tuple(o[:2]) for o in off.second[0]}
    assert second == {(1, 1), (-1, 1), (-1, -1), (1, -1), (2, 0), (0, 2), (-2, 0), (0, -2)}
    g = lat.geometry(Lattice("hexagonal"))
    assert len(lat.neighbour_offsets(g, 6, True).second[0]) == 12


def test_tie_rule_is_deterministic_for_k5():
    c = tensile(Lattice("centred_rectangular"), neighbours=Neighbours(k=5))
    m1, m2 = build_model(c), build_model(c)
    assert np.array_equal(m1.neighbours.indices, m2.neighbours.indices)
    assert np.array_equal(m1.reference, m2.reference)
    # every site's fifth neighbour is the one at +x (angle 0 beats 180 degrees)
    v = m1.neighbours.vector.reshape(m1.n_body, 5, 2)
    assert np.allclose(v[:, 4], [1.0, 0.0])


def test_body_is_x_major_and_categories():
    m = build_model(tensile(w=4.0, h=2.0))
    body = m.reference[: m.n_body]
    assert np.array_equal(body[:4], [[0, 0], [0, 1], [0, 2], [1, 0]])
    assert m.site_number(0) == 1 and m.site_index(4) == 3
    assert set(np.unique(m.kind)) == {0, 1, 2}
    assert np.all(m.kind[m.n_body :] == FRAME)
    assert np.array_equal(m.leader_region[:3], [0, 0, 0])
    assert np.array_equal(m.leader_region[m.n_body - 3 : m.n_body], [1, 1, 1])
    assert np.all(m.leader_region[m.n_body :] == -1)


@pytest.mark.parametrize("kind", LATTICES)
@pytest.mark.parametrize("second", [False, True])
def test_frame_is_every_outside_neighbour(kind, second):
    m = build_model(tensile(Lattice(kind), neighbours=Neighbours(second_shell=second)))
    nbh = m.neighbours
    assert set(np.unique(nbh.indices[nbh.indices >= m.n_body])) == set(range(m.n_body, m.n_sites))
    # the frame is outside the shape
    assert not m.case.shape.contains(m.reference[m.n_body :], 1e-9).any()


def test_frame_sites_follow_all_their_nearest_body_sites():
    m = build_model(tensile(Lattice("hexagonal")))
    F = m.frame_matrix.tocsr()
    body = m.reference[: m.n_body]
    counts = np.diff(F.indptr)
    assert {1, 2, 3} <= set(counts)  # edges and corners have ties
    for f in range(m.n_frame):
        d = np.hypot(*(body - m.reference[m.n_body + f]).T)
        nearest = np.flatnonzero(d <= d.min() + 1e-9)
        cols = F.indices[F.indptr[f] : F.indptr[f + 1]]
        assert set(cols) == set(nearest)
        assert np.allclose(F.data[F.indptr[f] : F.indptr[f + 1]], 1.0 / len(nearest))


def test_astm_and_polygon_bodies():
    s = ASTMD638("I", scale=30 / 19)
    left, right = s.grips()
    c = Case("astm", "d", s, Lattice("square"), leaders=(LeaderRegion("left", left), LeaderRegion("right", right)))
    m = build_model(c)
    assert m.case.shape.contains(m.reference[: m.n_body], 1e-9).all()
    assert m.reference[: m.n_body, 1].max() == 30.0
    tri = Polygon(((0, 0), (6, 0), (0, 6)))
    c = Case("tri", "d", tri, leaders=(LeaderRegion("left", Box(xmax=0)),))
    assert build_model(c).n_body == 28


def test_tracked_is_nearest_body_site():
    from pbd_vs_fem.case import Tracked

    c = tensile(tracked=(Tracked("c", 5.2, 2.9),))
    m = build_model(c)
    assert np.array_equal(m.reference[m.tracked_indices[0]], [5.0, 3.0])
