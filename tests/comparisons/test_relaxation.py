"""The relaxation study (comparisons/relaxation.py) on states with known answers."""

import math

import numpy as np
import pytest

from pbd_vs_fem.comparisons.studies.relaxation import decay_rate, mirror_offset, relaxation_run, symmetry_table


def test_decay_rate_of_an_exponential():
    s = np.arange(0, 2001, 50)
    assert decay_rate(s, 0.3 * np.exp(-0.004 * s)) == pytest.approx(0.004, rel=1e-9)
    # only the late half counts: an early fast transient does not enter
    early = np.where(s < 800, 5.0 * np.exp(-0.02 * s), 0.0)
    assert decay_rate(s, 0.3 * np.exp(-0.004 * s) + early) == pytest.approx(0.004, rel=1e-3)
    # a growing distance has a negative rate
    assert decay_rate(s, np.exp(0.001 * s)) == pytest.approx(-0.001, rel=1e-9)


def test_decay_rate_from_four_points_and_without_exact_zeros():
    s = np.arange(4.0)
    assert decay_rate(s, np.exp(-0.1 * s)) == pytest.approx(0.1, rel=1e-9)
    # a distance that reached exactly 0 (converged) is left out of the log fit
    s = np.arange(0, 200, 10.0)
    dd = np.exp(-0.02 * s)
    dd[-1] = 0.0
    assert decay_rate(s, dd) == pytest.approx(0.02, rel=1e-9)


def test_decay_rate_needs_points():
    assert math.isnan(decay_rate([1, 2, 3], [1.0, 0.5, 0.25]))
    assert math.isnan(decay_rate(np.arange(10), np.zeros(10)))


def test_mirror_offset_of_a_held_and_pulled_strip(strip_case):
    case = strip_case(d=0.4)
    assert mirror_offset(case) == (pytest.approx(0.4), pytest.approx(0.0))


def test_mirror_offset_of_two_moving_ends_in_either_order(strip_case):
    """u(p) = R u(m(p)) + offset relates the two ends: offset_x = d_right_x +
    d_left_x, offset_y = d_right_y - d_left_y, whichever region is listed first."""
    from dataclasses import replace

    from pbd_vs_fem.case import LeaderRegion, Program

    base = strip_case(width=12.0, height=4.0)
    held, pulled = base.leaders
    left = LeaderRegion("left", held.region, Program(velocity=(-0.2, 0.1), ramp_steps=1))
    right = LeaderRegion("right", pulled.region, Program(velocity=(0.3, 0.05), ramp_steps=1))
    for order in ((left, right), (right, left)):
        off = mirror_offset(replace(base, leaders=order))
        assert off == (pytest.approx(0.1), pytest.approx(-0.05))
    with pytest.raises(ValueError, match="two leader regions"):
        mirror_offset(replace(base, leaders=(left,)))


def test_symmetry_table_of_the_clamped_strip(strip_case):
    """The strip's fixed point is u_x = eps x, u_y = 0: mirror symmetric
    about both mid-lines, so its asymmetry is 0; a saved step of the
    relaxation is on its way there (nonzero distance, smaller later)."""
    case = strip_case(width=20.0, height=4.0, d=0.2)
    model, x_eq, eq_seconds, tr = relaxation_run(case, steps=400, every=100, extra=(50,))
    assert eq_seconds > 0 and 50 in list(tr.steps)
    ref = np.asarray(model.reference)
    f = np.asarray(model.kind) == 1
    np.testing.assert_allclose((x_eq - ref)[f, 0], 0.01 * ref[f, 0], atol=1e-12)
    fem_u = (x_eq - ref)[f]  # a "FEM" field equal to the fixed point
    rows = symmetry_table(case, model, tr, x_eq, fem_u, (50, 400, 123))
    assert [r.label for r in rows] == ["step 50", "step 400", "exact equilibrium"]
    eq = rows[-1]
    assert eq.step == -1  # the fixed point belongs to no step
    assert eq.distance_rms == 0 and eq.distance_max == 0 and eq.error_fem_rms == 0
    assert eq.asymmetry_lr == pytest.approx(0.0, abs=1e-12) and eq.asymmetry_ud == pytest.approx(0.0, abs=1e-12)
    s50, s400 = rows[0], rows[1]
    assert s50.distance_rms > s400.distance_rms > 0
    assert s50.distance_max >= s50.distance_rms
    assert s50.error_fem_rms == pytest.approx(s50.distance_rms)  # the "FEM" field is the fixed point
    # the Jacobi relaxation from the held end is not left-right symmetric on its way
    assert s50.asymmetry_lr > 1e-3


def test_symmetry_table_of_a_known_asymmetric_state(strip_case):
    """A lift u = (0, c y) of the strip 0 <= y <= H: mirrored about y = H/2
    it becomes (0, -c (H - y)), so its up-down defect is c H at every site;
    mirrored left-right it is unchanged, so its defect is the pull d the
    mirror's offset expects."""
    from types import SimpleNamespace

    d, c, H = 0.2, 0.05, 4.0
    case = strip_case(width=20.0, height=H, d=d)
    model, x_eq, _, _ = relaxation_run(case, steps=1, every=1)
    ref = np.asarray(model.reference)
    lifted = ref + np.column_stack([np.zeros(len(ref)), c * ref[:, 1]])
    tr = SimpleNamespace(steps=np.array([0, 7]), positions=np.stack([ref, lifted]))
    f = np.asarray(model.kind) == 1
    rows = symmetry_table(case, model, tr, x_eq, (x_eq - ref)[f], (7,))
    r = rows[0]
    assert r.label == "step 7" and r.step == 7
    assert r.asymmetry_ud == pytest.approx(c * H / d, rel=1e-9)
    assert r.asymmetry_lr == pytest.approx(1.0, rel=1e-9)
    dist = np.column_stack([-0.01 * ref[f, 0], c * ref[f, 1]])
    n = np.hypot(dist[:, 0], dist[:, 1])
    assert r.distance_rms == pytest.approx(np.sqrt(np.mean(n * n)) / d, rel=1e-9)
    assert r.distance_max == pytest.approx(n.max() / d, rel=1e-9)
