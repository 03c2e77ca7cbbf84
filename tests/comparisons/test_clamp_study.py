"""The clamp study's clamped-rectangle rows in docs/model.md ("Where the FEM
clamp line lies") are what the code gives: the error at the documented
ν_fit (and that ν is the minimum), the lattice error and the model-form
error, per clamp convention and spacing."""

import dataclasses
import re
from pathlib import Path

import pytest

from pbd_vs_fem.catalogue import get_case
from pbd_vs_fem.comparisons.measures import continuum as ct
from pbd_vs_fem.comparisons.measures import engines
from pbd_vs_fem.comparisons.studies.solve import solve_both

DOC = (Path(__file__).resolve().parents[2] / "docs" / "model.md").read_text(encoding="utf-8")


def _num(s):
    return float(s.replace("−", "-"))


def documented_rows():
    rows = []
    for line in DOC.splitlines():
        if line.startswith("| clamped rectangle"):
            c = [x.strip() for x in line.strip("|").split("|")]
            a = 0.5 if c[1] == "1/2" else float(c[1])
            rows.append((a, c[2], *map(_num, c[3:7])))
    return rows


ROWS = documented_rows()


def test_the_table_holds_every_convention_at_both_spacings():
    assert sorted((a, cl) for a, cl, *_ in ROWS) == sorted((a, cl) for a in (0.5, 1.0) for cl in ct.CLAMPS)


@pytest.mark.parametrize("a", [1.0, 0.5])
def test_clamped_rectangle_rows_are_recomputed(a):
    base = get_case("astm_square_rectangle")
    case = dataclasses.replace(base, lattice=dataclasses.replace(base.lattice, a=a))
    s = solve_both(case, every=None, clamp="sites")  # the PBD side does not depend on the clamp
    d = case.leader_displacements(case.steps)
    scale = case.max_leader_displacement()
    for ra, clamp, nu, err, lattice, model in ROWS:
        if ra != a:
            continue
        field = s.field if clamp == "sites" else engines.FEMField(ct.clamp_case(s.pbd_model, clamp), s.sites.points)
        f = field.error_function(s.sites.u, d, scale)
        got = f(nu)
        if clamp == "sites":
            split = ct.error_split(s.pbd_model, s.sites, field.at(d, nu), scale, case.fem.h, clamp)
            # the lattice holds its leader columns: FEM clamped there is exact
            assert got < 1e-12 and split["error_rms_lattice"] < 1e-12, (a, clamp, got)
            continue
        # the documented ν_fit is the minimum (to its 4 decimals) and the error there is the table's
        assert got == pytest.approx(err, rel=5e-3), (a, clamp, got)
        h = 5e-3
        em, ep = f(nu - h) ** 2, f(nu + h) ** 2
        assert min(em, ep) > got**2
        # the minimum of e² through the three points (a parabola to high order so close to it)
        best = nu + h / 2 * (em - ep) / (em - 2 * got**2 + ep)
        assert best == pytest.approx(nu, abs=1e-4), (a, clamp, best)  # 4 decimals and the fit's tolerance
        split = ct.error_split(s.pbd_model, s.sites, field.at(d, best), scale, case.fem.h, clamp)
        assert split["error_rms_lattice"] == pytest.approx(lattice, rel=5e-3), (a, clamp)
        # the model-form part is tiny here (both fields are nearly linear in x) and
        # changes fast with ν near ν_fit: below 1e-5 of the pull, as the table's entries
        assert split["error_rms_model"] < 1e-5 and model < 1e-5, (a, clamp, split["error_rms_model"])
