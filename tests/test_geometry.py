import math

import numpy as np
import pytest

from pbd_vs_fem.geometry import ASTM_D638, ASTMD638, Box, Polygon, Rectangle


def _shoelace(p):
    return 0.5 * np.sum(p[:, 0] * np.roll(p[:, 1], -1) - np.roll(p[:, 0], -1) * p[:, 1])


@pytest.mark.parametrize("kind", list(ASTM_D638))
def test_astm_boundary_is_closed_ccw_and_matches_the_standard(kind):
    s = ASTMD638(kind, scale=2.0)
    segs = s.boundary()
    for a, b in zip(segs, segs[1:] + segs[:1]):
        assert np.allclose(a.end, b.start, atol=1e-12)
    x0, y0, x1, y1 = s.bounds
    assert (x1, y1) == pytest.approx((2 * ASTM_D638[kind]["L0"], 2 * ASTM_D638[kind]["W0"]))
    poly = s.polygon(math.radians(0.05))
    assert _shoelace(poly) > 0  # counter-clockwise
    assert _shoelace(poly) == pytest.approx(s.area, rel=1e-6)
    # narrow section width and length
    W, L = s.dim("W"), s.dim("L")
    assert 2 * s.half_width(0.5 * x1) == pytest.approx(W)
    assert 2 * s.half_width(0.5 * (x1 - L) + 1e-9) == pytest.approx(W, abs=1e-6)
    assert 2 * s.half_width(0.0) == pytest.approx(s.dim("W0"))


@pytest.mark.parametrize("kind", list(ASTM_D638))
def test_astm_fillets_are_tangent(kind):
    s = ASTMD638(kind, scale=1.0)
    arcs = [g for g in s.boundary() if g.kind == "arc"]
    assert len(arcs) == (8 if kind == "IV" else 4)
    R = s.dim("R")
    W, W0 = s.dim("W"), s.dim("W0")
    for a in arcs:
        r0 = np.hypot(*np.subtract(a.start, a.centre))
        r1 = np.hypot(*np.subtract(a.end, a.centre))
        assert r0 == pytest.approx(r1)
        # an arc touching the narrow section meets it tangentially:
        # the radius there is vertical
        for p in (a.start, a.end):
            if abs(abs(p[1] - 0.5 * W0) - 0.5 * W) < 1e-9:
                assert p[0] == pytest.approx(a.centre[0], abs=1e-9)
                assert r0 == pytest.approx(R)
    if kind == "IV":
        # the outer arc (RO) is tangent to the wide edge: radius vertical there
        outer = [a for a in arcs if np.hypot(*np.subtract(a.start, a.centre)) == pytest.approx(s.dim("RO"))]
        assert len(outer) == 4
        for a in outer:
            p = a.start if abs(abs(a.start[1] - 0.5 * W0) - 0.5 * W0) < 1e-9 else a.end
            assert p[0] == pytest.approx(a.centre[0], abs=1e-9)


def test_astm_contains_boundary_and_rejects_outside():
    s = ASTMD638("I", 30 / 19)
    p = s.polygon(math.radians(1))
    assert s.contains(p).all()
    hw = s.half_width(p[:, 0])
    out = p.copy()
    out[:, 1] = 15 + np.sign(p[:, 1] - 15) * (hw + 1e-6)
    keep = (p[:, 0] > 1e-3) & (p[:, 0] < s.bounds[2] - 1e-3)
    assert not s.contains(out[keep]).any()
    g1, g2 = s.grips()
    assert g1.xmax == pytest.approx(0.5 * (165 - 115) * 30 / 19)
    assert g2.xmin == pytest.approx(s.bounds[2] - g1.xmax)
    gauge = s.gauge()
    assert gauge.xmax - gauge.xmin == pytest.approx(50 * 30 / 19)


def test_rectangle_and_box():
    r = Rectangle(4, 2)
    pts = np.array([[0, 0], [4, 2], [2, 1], [4.1, 1], [2, -0.01]])
    assert r.contains(pts).tolist() == [True, True, True, False, False]
    assert Box(xmin=3).contains(pts).tolist() == [False, True, False, True, False]
    with pytest.raises(ValueError, match="Box is empty"):
        Box(xmin=2, xmax=1)
    with pytest.raises(ValueError, match="width"):
        Rectangle(0, 1)


def test_polygon_orientation_contains_and_simplicity():
    cw = Polygon([(0, 0), (0, 1), (1, 1), (1, 0)])
    assert cw.area == pytest.approx(1.0)  # normalised to counter-clockwise
    tri = Polygon([(0, 0), (2, 0), (0, 2)])
    assert tri.contains([[0.5, 0.5], [1, 1], [1.01, 1.01], [0, 0]]).tolist() == [True, True, False, True]
    with pytest.raises(ValueError, match="not simple"):
        Polygon([(0, 0), (1, 1), (1, 0), (0, 1)])
    with pytest.raises(ValueError, match="at least 3"):
        Polygon([(0, 0), (1, 1)])
    with pytest.raises(ValueError, match="unknown ASTM D638 type"):
        ASTMD638("II", 1.0)
