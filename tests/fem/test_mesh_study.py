"""benchmarks/mesh_quality_study.py: its angle measure and its ODT +
constrained-Delaunay rounds, on which its reported numbers rest."""
import importlib.util
from pathlib import Path

import numpy as np
import pytest

from pbd_vs_fem.fem.mesh import angle_quality, mesh_shape
from pbd_vs_fem.geometry import Rectangle

_PATH = Path(__file__).resolve().parents[2] / "benchmarks" / "mesh_quality_study.py"


@pytest.fixture(scope="module")
def study():
    spec = importlib.util.spec_from_file_location("mesh_quality_study", _PATH)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_smallest_angles_known_triangles(study):
    p = np.array([[0, 0], [1, 0], [0.5, np.sqrt(3) / 2], [0, 1], [2, 0]], float)
    t = np.array([[0, 1, 2], [0, 1, 3], [0, 4, 3]])
    np.testing.assert_allclose(study.smallest_angles(p, t), [60.0, 45.0, np.degrees(np.arctan(0.5))], atol=1e-12)


def test_smallest_angles_agree_with_angle_quality(study):
    m = mesh_shape(Rectangle(20, 10), 1.0).mesh
    s = study.smallest_angles(m.p.T, m.t.T)
    q = angle_quality(m.p, m.t)
    assert s.min() == pytest.approx(q["min_angle"], abs=1e-9)
    assert np.percentile(s, 1) == pytest.approx(q["angle_p1"], abs=1e-9)


def test_odt_rounds_keep_the_pslg_and_never_lose_angle(study):
    shape = Rectangle(12, 6)
    P, S, fixed = study.placed_points(shape, (), 1.0)
    m0 = study.odt_cdt(P, S, fixed, 0)[0]
    m, p, t, r = study.odt_cdt(P, S, fixed, 3)
    assert m >= m0 and m == pytest.approx(study.smallest_angles(p, t).min())
    np.testing.assert_array_equal(p[: fixed.sum()], P[fixed])  # the PSLG's vertices did not move
    x = p[t]
    area = 0.5 * ((x[:, 1, 0] - x[:, 0, 0]) * (x[:, 2, 1] - x[:, 0, 1]) - (x[:, 2, 0] - x[:, 0, 0]) * (x[:, 1, 1] - x[:, 0, 1]))
    assert np.all(area > 0) and area.sum() == pytest.approx(72.0, rel=1e-12)  # no inverted element, covers the shape
    edges = {tuple(sorted(e)) for tri in t for e in ((tri[0], tri[1]), (tri[1], tri[2]), (tri[0], tri[2]))}
    assert all(tuple(sorted(s)) in edges for s in S)  # every PSLG segment is a mesh edge
