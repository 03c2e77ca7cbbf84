"""Every catalogue case runs (at a reduced step count) and writes the contract files."""

import numpy as np
import pytest

from pbd_vs_fem.catalogue import CASES
from pbd_vs_fem.cli import main
from pbd_vs_fem.pbd import build_model


def _figure_kind(case):
    """What the paper-like figures depend on: the lattice (its triangulation),
    fracture (the crack drawing), tracked sites (the time-series figure), the
    field drawn and the body's shape; not the neighbourhood or the rule."""
    return (case.lattice.kind, case.fracture is not None, bool(case.tracked), case.figure_field, type(case.shape))


#: One case of each figure kind draws its figures; the rest run with
#: --no-figures (the figures cost three quarters of this test's time and draw
#: the same way for cases of one kind).
FIGURE_CASES = {next(n for n, c in CASES.items() if _figure_kind(c) == k) for k in map(_figure_kind, CASES.values())}


def test_figure_cases_cover_every_figure_kind():
    assert {_figure_kind(CASES[n]) for n in FIGURE_CASES} == {_figure_kind(c) for c in CASES.values()}
    assert len(FIGURE_CASES) < len(CASES)


@pytest.mark.parametrize("name", list(CASES))
def test_catalogue_case_runs_and_writes_the_contract(name, tmp_path):
    case = CASES[name]
    out = tmp_path / name
    steps = 6
    figures = name in FIGURE_CASES
    argv = ["run", name, "--out", str(out), "--steps", str(steps), "--every", "1"]
    assert main(argv + ([] if figures else ["--no-figures"])) == 0
    with np.load(out / "pbd.npz") as z:
        N = len(z["reference"])
        assert z["reference"].shape == (N, 2)
        assert z["kind"].shape == (N,) and np.issubdtype(z["kind"].dtype, np.integer)
        assert set(np.unique(z["kind"])) <= {0, 1, 2} and (z["kind"] == 0).any() and (z["kind"] == 1).any()
        assert z["steps"].tolist() == list(range(steps + 1))
        assert z["positions"].shape == (steps + 1, N, 2)
        assert z["pe1"].shape == z["pe2"].shape == (steps + 1, N)
        assert np.array_equal(z["positions"][0], z["reference"])
        # the leaders are where their programs put them
        model = build_model(case)
        lead = np.flatnonzero(z["kind"] == 0)
        u = z["positions"][-1, lead] - z["reference"][lead]
        expect = case.leader_displacements(steps)[model.leader_region[lead]]
        assert np.allclose(u, expect, atol=1e-12)
    assert (out / "pbd.pvd").exists()
    if not figures:
        assert not list(out.glob("*.png"))  # --no-figures: pbd.npz and the VTU series only
        return
    assert (out / "configuration.png").stat().st_size > 0
    if case.tracked:
        assert list(out.glob("tracked_*.png"))


@pytest.mark.parametrize("name", list(CASES))
def test_catalogue_tracked_sites_are_followers_where_the_case_says(name):
    case = CASES[name]
    model = build_model(case)
    for t, i in zip(case.tracked, model.tracked_indices):
        assert model.kind[i] == 1, (t, model.reference[i])
        assert np.hypot(*(model.reference[i] - (t.x, t.y))) <= case.lattice.a


def test_shear_fracture_description_holds():
    """The description says: no bond breaks at the paper's 2.5, a threshold
    of 2.0 breaks the top row loose from step 73."""
    import dataclasses as dc

    from pbd_vs_fem.pbd import run

    case = CASES["shear_square_fracture"]
    assert run(build_model(case), every=None, progress=False).broken[-1] == 0
    lower = dc.replace(case, fracture=dc.replace(case.fracture, first_shell=2.0))
    tr = run(build_model(lower), every=1, progress=False)
    assert int(tr.steps[np.argmax(tr.broken > 0)]) == 73
    assert tr.broken[-1] == 17  # the bonds under the 17 top-row leaders
