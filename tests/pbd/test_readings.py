"""The readings of the paper as case options: each one changes the result
of a small case in the way its definition fixes."""

import re

import numpy as np
import pytest

from pbd_vs_fem.case import Fracture, Frame, Lattice, Neighbours
from pbd_vs_fem.casefile import CaseFileError, case_from_dict, case_to_dict
from pbd_vs_fem.pbd import State, build_model, run, step
from pbd_vs_fem.pbd.fracture import bond_distance, newly_broken, thresholds

from pbd_helpers import tensile

CRECT = Lattice("centred_rectangular", a=1.0, b=1.5)


def _readings_case():
    return tensile(
        CRECT, neighbours=Neighbours(k=5, tie="-x"), frame=Frame("static"),
        fracture=Fracture(2.0, fictitious="reference", distance="manhattan", leader_bonds=False),
    )


def test_readings_round_trip_through_the_case_file():
    c = _readings_case()
    assert case_from_dict(case_to_dict(c)) == c
    d = case_to_dict(c)
    assert d["frame"] == {"rule": "static"} and d["neighbours"]["tie"] == "-x"
    assert (d["fracture"]["fictitious"], d["fracture"]["distance"], d["fracture"]["leader_bonds"]) == (
        "reference", "manhattan", False)
    # defaults are the paper's reading as this project has always read it
    d0 = case_to_dict(tensile(fracture=Fracture(2.0)))
    assert d0["frame"]["rule"] == "copy" and d0["neighbours"]["tie"] == "+x"
    assert (d0["fracture"]["fictitious"], d0["fracture"]["distance"], d0["fracture"]["leader_bonds"]) == (
        "neutral", "euclidean", True)


@pytest.mark.parametrize(
    "section, key, value, make",
    [("frame", "rule", "mirror", lambda v: Frame(v)), ("neighbours", "tie", "+y", lambda v: Neighbours(tie=v)),
     ("fracture", "fictitious", "moving", lambda v: Fracture(1.0, fictitious=v)),
     ("fracture", "distance", "chebyshev", lambda v: Fracture(1.0, distance=v)),
     ("fracture", "leader_bonds", "no", lambda v: Fracture(1.0, leader_bonds=v))],
)
def test_a_bad_reading_is_named_with_what_is_accepted(section, key, value, make):
    d = case_to_dict(_readings_case())
    d[section][key] = value
    with pytest.raises(CaseFileError, match=re.escape(f"{section}.{key} = {value!r}: expected")):
        case_from_dict(d)
    with pytest.raises(ValueError, match=f"{key}.*{re.escape(repr(value))}|{re.escape(repr(value))}.*accepted"):
        make(value)


def _interior_bonds(tie):
    m = build_model(tensile(CRECT, w=6.0, h=6.0, neighbours=Neighbours(k=5, tie=tie)))
    j = int(np.argmin(np.hypot(*(m.reference[: m.n_body] - [3.0, 3.0]).T)))
    return {tuple(np.round(v, 6)) for v in m.neighbours.vector[m.neighbours.indptr[j] : m.neighbours.indptr[j + 1]]}


def test_tie_rule_decides_which_x_neighbour_k5_keeps():
    centres = {(0.5, 0.75), (-0.5, 0.75), (-0.5, -0.75), (0.5, -0.75)}
    assert _interior_bonds("+x") == centres | {(1.0, 0.0)}
    assert _interior_bonds("-x") == centres | {(-1.0, 0.0)}


def test_static_frame_stays_at_rest_copy_frame_moves():
    for rule, moves in (("copy", True), ("static", False)):
        m = build_model(tensile(steps=12, frame=Frame(rule)))
        tr = run(m, every=None)
        frame_u = np.abs(tr.state.positions[m.n_body:] - m.reference[m.n_body:]).max()
        assert (frame_u > 0.1) if moves else frame_u == 0.0
    # and the static frame pins the relaxed state: the followers' mean pull is smaller
    ux = {}
    for rule in ("copy", "static"):
        m = build_model(tensile(steps=12, frame=Frame(rule)))
        tr = run(m, every=None)
        ux[rule] = (tr.state.positions - m.reference)[m.follower, 0].mean()
    assert ux["static"] < ux["copy"]


def test_fictitious_reference_returns_a_detached_piece_neutral_keeps_it():
    """Every bond broken and the followers shifted by +1: the neutral point
    moves with its follower (votes u_j(t-1): stays), the reference point is
    the lattice's rest position (votes 0: back in one step)."""
    for fict, expect in (("neutral", 1.0), ("reference", 0.0)):
        m = build_model(tensile(fracture=Fracture(100.0, fictitious=fict)))
        x = m.reference.copy()
        x[m.follower, 0] += 1.0
        s = step(m, State(0, x, np.ones(m.neighbours.nnz, bool)))
        np.testing.assert_allclose((s.positions - m.reference)[m.follower, 0], expect, atol=1e-14)


def test_fracture_distance_measures():
    m = build_model(tensile(w=2.0, h=2.0))
    nbh = m.neighbours
    u = np.zeros((m.n_sites, 2))
    b = 0  # one bond, stretched to the vector (1.5, 1.5) + its own
    j, k = nbh.rows[b], nbh.indices[b]
    u[k] = np.array([1.5, 1.5]) - nbh.vector[b]
    d = {name: bond_distance(nbh, u, name)[b] for name in ("euclidean", "squared", "manhattan")}
    assert d == pytest.approx({"euclidean": 1.5 * np.sqrt(2), "squared": 4.5, "manhattan": 3.0})
    none = np.zeros(nbh.nnz, bool)
    thr = np.full(nbh.nnz, 2.5)
    hits = {name: bool(newly_broken(nbh, u, none, thr, name)[b]) for name in d}
    assert hits == {"euclidean": False, "squared": True, "manhattan": True}
    with pytest.raises(ValueError, match="chebyshev.*accepted: euclidean, squared, manhattan"):
        bond_distance(nbh, u, "chebyshev")


def test_leader_bonds_false_never_breaks_a_bond_to_a_leader():
    lead_bond = {}
    for keep in (True, False):
        m = build_model(tensile(v=(1.5, 0.0), ramp=10, steps=10, fracture=Fracture(1.8, leader_bonds=keep)))
        tr = run(m, every=None)
        lead = m.leader_region >= 0
        nbh = m.neighbours
        to_leader = lead[nbh.rows] | lead[nbh.indices]
        lead_bond[keep] = int((tr.state.broken & to_leader).sum())
        assert np.isinf(thresholds(m)[to_leader]).all() != keep
    assert lead_bond[True] > 0 and lead_bond[False] == 0


def test_a_frame_site_follows_the_side_it_is_still_bonded_to():
    """Regression: a frame site shared by two body sites on either side of a
    crack used to take their mean and float in the gap."""
    c = tensile(CRECT, w=6.0, h=3.0, v=(0.0, 0.0), fracture=Fracture(100.0))
    m = build_model(c)
    nb = m.n_body
    F = m.frame_matrix.tocsr()
    shared = [f for f in range(m.n_frame) if F.indptr[f + 1] - F.indptr[f] == 2]
    f = next(f for f in shared if abs(m.reference[nb + f, 0] - 3.0) < 0.6 and m.reference[nb + f, 1] > 3.0)
    j1, j2 = sorted(F.indices[F.indptr[f] : F.indptr[f + 1]], key=lambda j: m.reference[j, 0])
    xc = m.reference[nb + f, 0] + 0.25  # the crack passes just right of the frame site
    nbh = m.neighbours
    side = m.reference[:, 0] > xc
    broken = side[nbh.rows] != side[nbh.indices]
    x = m.reference.copy()
    x[side, 0] += 3.0  # the right piece moved away
    s = step(m, State(0, x, broken))
    u = s.positions - m.reference
    np.testing.assert_allclose(u[nb + f], u[j1], atol=1e-14)  # the left side, not the mean
    assert abs(u[nb + f, 0] - 0.5 * (u[j1, 0] + u[j2, 0])) > 1.0
    # without the crack it is the mean of its two sites
    s0 = step(m, State(0, m.reference.copy(), np.zeros(nbh.nnz, bool)))
    assert np.allclose(s0.positions, m.reference)


def test_follower_frame_never_copies_a_leader():
    m_copy = build_model(tensile(frame=Frame("copy")))
    m_fol = build_model(tensile(frame=Frame("follower")))
    lead = m_copy.leader_region[: m_copy.n_body] >= 0
    assert lead[m_copy.frame_matrix.tocsr().indices].any()  # copy: frame sites beside the grips copy leaders
    F = m_fol.frame_matrix.tocsr()
    assert not lead[F.indices].any() and np.allclose(F.sum(axis=1), 1.0)
    # the frame beside a moving leader now lags: the runs differ
    a = run(m_copy, every=None).state.positions
    b = run(m_fol, every=None).state.positions
    assert np.abs(a - b).max() > 1e-3


@pytest.mark.parametrize("name", ["tensile_rect_centred_2g_fracture", "tensile_honeycomb_fracture"])
def test_kernel_and_scipy_paths_agree_on_cracks_under_shared_frame_sites(name):
    """Bonds break mid-run under frame sites shared by two body sites: both
    step paths re-assign those frame sites and record the same break steps."""
    from pbd_vs_fem.catalogue import get_case

    m = build_model(get_case(name))
    a = run(m, steps=60, every=None, backend="numba", progress=False)
    b = run(m, steps=60, every=None, backend="scipy", progress=False)
    assert a.break_step.max() > 0
    assert np.array_equal(a.break_step, b.break_step)
    np.testing.assert_allclose(a.state.positions, b.state.positions, atol=1e-9)
