"""rule.da (case.Rule, rule_kinds.DA_FORMS): the form of the Poisson rule's
da, which the paper gives only as "a function of the distance from the
central axis". "linear" (default) is -(y0 - y_c)/h, "sign" is
-sign(y0 - y_c), y_c the body's mid-height and h its half-height
(docs/model.md)."""

import numpy as np
import pytest

from pbd_vs_fem.case import Rule
from pbd_vs_fem.catalogue import CASES
from pbd_vs_fem.pbd import build_model, equilibrium, run
from pbd_vs_fem.rule_kinds import DA_FORMS

from pbd_helpers import needs_numba, reference_step, tensile


def _case(da, K=0.02, h=4.0):
    return tensile(w=8.0, h=h, v=(0.05, 0.0), ramp=5, steps=12, rule=Rule("poisson", K=K, da=da))


@pytest.mark.parametrize("h", [4.0, 3.0])
def test_each_form_is_its_formula_on_the_body(h):
    """On rows y = 0..h (mid-height h/2, on a row for h = 4, between two
    for h = 3): linear -(y - h/2)/(h/2), sign -1 above, +1 below, 0 on the
    axis."""
    lin, sgn = build_model(_case("linear", h=h)), build_model(_case("sign", h=h))
    y = lin.reference[: lin.n_body, 1]
    np.testing.assert_array_equal(lin.da, -(y - h / 2) / (h / 2))
    np.testing.assert_array_equal(sgn.da, np.where(y > h / 2, -1.0, np.where(y < h / 2, 1.0, 0.0)))
    assert (sgn.da == 0).any() == (h == 4.0)


def test_the_catalogues_poisson_cases_keep_the_linear_form():
    """The default is the form the published numbers were computed with."""
    assert list(DA_FORMS)[0] == "linear" and Rule("poisson").da == "linear"
    m = build_model(CASES["shear_square_poisson"])
    y = m.reference[: m.n_body, 1]
    np.testing.assert_array_equal(m.da, -(y - 8.0) / 8.0)


def test_the_form_changes_u_y_only_linearly_in_K_and_odd_about_the_axis():
    """The x update never reads y, so u_x is the same under every form;
    u_y changes with the form, stays linear in K (u_y = K v) and, the
    clamped strip being symmetric about its axis, odd about it."""
    def u_eq(da, K=0.02):
        m = build_model(_case(da, K=K))
        return equilibrium(m) - m.reference

    u = {da: u_eq(da) for da in DA_FORMS}
    m = build_model(_case("linear"))
    np.testing.assert_allclose(u["sign"][:, 0], u["linear"][:, 0], rtol=0, atol=1e-12)
    assert np.abs(u["sign"][:, 1] - u["linear"][:, 1]).max() > 1e-3
    ref = m.reference
    mirror = [int(np.flatnonzero(np.hypot(*(ref - [x, 4.0 - y]).T) < 1e-9)[0]) for x, y in ref]
    for da, uu in u.items():
        np.testing.assert_allclose(u_eq(da, K=0.04)[:, 1], 2 * uu[:, 1], rtol=1e-9, atol=1e-14)
        np.testing.assert_allclose(uu[mirror, 1], -uu[:, 1], rtol=0, atol=1e-12)


def test_the_sign_form_steps_as_the_per_site_transcription_of_the_rule():
    model = build_model(_case("sign"))
    traj = run(model, steps=6, every=1, backend="scipy", progress=False)
    x, broken = model.reference.copy(), np.zeros(model.neighbours.nnz, dtype=bool)
    for t in range(1, 7):
        x, broken = reference_step(model, x, broken, t)
        np.testing.assert_allclose(traj.positions[t], x, rtol=0, atol=1e-12)


@needs_numba
def test_the_compiled_step_reads_the_form_as_the_plain_one():
    model = build_model(_case("sign"))
    a = run(model, steps=12, every=1, backend="scipy", progress=False)
    b = run(model, steps=12, every=1, backend="numba", progress=False)
    np.testing.assert_allclose(b.positions, a.positions, rtol=0, atol=1e-12)


def test_an_unknown_form_and_a_form_without_the_coupling_are_refused():
    with pytest.raises(ValueError, match=r"unknown rule.da 'cubic'; accepted: linear, sign"):
        Rule("poisson", K=0.01, da="cubic")
    with pytest.raises(ValueError, match=r"rule.da = 'sign' is used only by rule 'poisson'"):
        Rule("barycentre", da="sign")
