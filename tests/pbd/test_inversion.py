"""The Poisson rule's inversion bound (pbd/inversion.py, docs/model.md
"How large K may be"): the bound is where the relaxed state first flips a
lattice triangle, on both sides of it, and the docs' numbers are computed."""

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from pbd_vs_fem.case import Fracture, LeaderRegion, Program, Rule
from pbd_vs_fem.catalogue import get_case
from pbd_vs_fem.geometry import Box
from pbd_vs_fem.pbd import build_model, equilibrium, run
from pbd_vs_fem.pbd.inversion import area_ratios, check_poisson_k, load_levels, poisson_k_bound

from pbd_helpers import tensile

NUMBERS = json.loads((Path(__file__).resolve().parents[2] / "docs" / "numbers.json").read_text(encoding="utf-8"))


def _with_K(model, K):
    return replace(model, case=replace(model.case, rule=Rule("poisson", K=float(K))))


@pytest.fixture(scope="module")
def small():
    model = build_model(tensile(w=10.0, h=4.0, v=(0.05, 0.0), ramp=5, steps=20, rule=Rule("poisson", K=1.0)))
    return model, poisson_k_bound(model)


def test_the_bound_is_where_the_relaxed_state_first_flips_a_triangle(small):
    model, b = small
    assert 0 < b.K < np.inf and b.n_triangles > 0
    r = {f: area_ratios(model, equilibrium(_with_K(model, f * b.K))) for f in (0.0, 0.5, 0.999, 1.0, 1.001)}
    assert r[0.0].min() > 0 and r[0.999].min() > 0
    assert abs(r[1.0].min()) < 1e-9  # degenerate exactly at the bound
    assert r[1.001].min() < 0
    # J is affine in K: the midpoint's ratios are the mean of the ends'
    np.testing.assert_allclose(r[0.5], 0.5 * (r[0.0] + r[1.0]), atol=1e-12)
    # the reported triangle is one that degenerates (the body is symmetric: so is its mirror image)
    from pbd_vs_fem.pbd.triangulation import triangulate

    c = model.reference[triangulate(model).triangles[np.abs(r[1.0]) < 1e-9]].mean(axis=1)
    assert np.abs(c - np.asarray(b.where)).max(axis=1).min() < 1e-12


def test_below_the_bound_no_step_of_the_run_flips_and_above_it_the_run_ends_folded(small):
    model, b = small
    below = run(_with_K(model, 0.99 * b.K), steps=300, every=1, progress=False)
    assert min(area_ratios(model, x).min() for x in below.positions) > 0
    above = run(_with_K(model, 1.05 * b.K), steps=300, every=None, progress=False)
    assert np.isfinite(above.positions).all()  # folded, not diverged
    assert area_ratios(model, above.positions[-1]).min() < 0


def test_check_refuses_at_and_beyond_the_bound_naming_K_and_the_bound(small):
    model, b = small
    assert check_poisson_k(_with_K(model, 0.99 * b.K)) == b
    for K in (b.K, 50.0):
        with pytest.raises(ValueError) as e:
            check_poisson_k(_with_K(model, K))
        msg = str(e.value)
        assert f"rule.K = {K:g}" in msg and f"{b.K:.4g}" in msg and "inside out" in msg
        assert "accepted: rule.K <" in msg and "--allow-inversion" in msg and "\n" not in msg


def test_the_bound_covers_the_load_path_of_a_proportional_program():
    c = tensile(v=(0.5, 0.0), ramp=10, steps=30, rule=Rule("poisson", K=0.1))
    np.testing.assert_allclose(load_levels(c), np.arange(1, 11) / 10)
    table = Program(table=((0, 0, 0), (5, 1.0, 0), (10, 1.0, 0.5)))
    c2 = replace(c, leaders=(c.leaders[0], LeaderRegion("right", Box(xmin=9.1), table)))
    assert load_levels(c2).tolist() == [1.0]  # not proportional: the relaxed state only


def test_no_bound_without_the_lateral_coupling_or_with_fracture():
    assert poisson_k_bound(build_model(tensile(rule=Rule("barycentre")))) is None
    assert poisson_k_bound(build_model(tensile(rule=Rule("poisson", K=0.1), fracture=Fracture(3.0)))) is None
    assert check_poisson_k(build_model(tensile(rule=Rule("poisson", K=1e6), fracture=Fracture(3.0)))) is None


@pytest.mark.parametrize("name", ["shear_square_poisson", "astm_square_poisson", "astm_rect_centred_cn5_poisson"])
def test_the_docs_bounds_are_computed(name):
    model = build_model(get_case(name))
    b = poisson_k_bound(model)
    assert b.K == pytest.approx(NUMBERS[f"poisson.bound.{name}"]["value"], rel=1e-9)
    flipped = float(np.mean(area_ratios(model, equilibrium(model)) <= 0))
    assert flipped == pytest.approx(NUMBERS[f"poisson.flipped.{name}"]["value"], abs=1e-12)
    assert (flipped > 0) == (model.case.rule.K >= b.K)


def test_no_bound_where_the_relaxed_state_does_not_exist(small, monkeypatch):
    from pbd_vs_fem.pbd import fixed_point

    model, _ = small

    def unsolvable(*a, **k):
        raise ValueError("equilibrium is not finite: some followers are not connected to any leader")

    monkeypatch.setattr(fixed_point, "equilibrium", unsolvable)
    assert poisson_k_bound(_with_K(model, 50.0)) is None
    assert check_poisson_k(_with_K(model, 50.0)) is None  # the run may still step it


def test_triangles_collapsed_without_K_do_not_set_the_bound(tmp_path):
    """The literal vote folds a honeycomb k = 2 chain onto a line with no
    leader moving: those triangles have zero area at K = 0 and K does not
    cause them; the bound comes from the triangles K turns, not from
    round-off (it was 8.9e-16 before they were left out)."""
    from pbd_vs_fem.case import Lattice, Neighbours

    case = tensile(Lattice("honeycomb"), w=4.0, h=4.0, v=(0.0, 0.0), ramp=0, steps=0,
                   neighbours=Neighbours(k=2), rule=Rule("poisson", K=0.03125, anchored=False))
    case = replace(case, leaders=(replace(case.leaders[0], region=Box(xmax=0.25)),
                                  replace(case.leaders[1], region=Box(xmin=2.0))))
    model = build_model(case)
    j_rest = area_ratios(model, equilibrium(_with_K_literal(model, 0.0)))
    assert (np.abs(j_rest) < 1e-9).any()  # collapsed at K = 0
    b = poisson_k_bound(model)
    assert b.K > 0.1
    live = j_rest > 1e-9
    assert area_ratios(model, equilibrium(_with_K_literal(model, 0.99 * b.K)))[live].min() > 0
    assert area_ratios(model, equilibrium(_with_K_literal(model, 1.01 * b.K)))[live].min() < 0
    check_poisson_k(model)  # the case's own K is accepted


def _with_K_literal(model, K):
    return replace(model, case=replace(model.case, rule=replace(model.case.rule, K=float(K))))
