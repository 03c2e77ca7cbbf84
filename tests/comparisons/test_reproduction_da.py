"""da's form in the Poisson rule, a choice the paper leaves open ("da is a
function of the distance from the central axis"), tried as a variant: the
default -(y0 - y_c)/h against -sign(y0 - y_c) (`rule_kinds.DA_FORMS`)."""


from pbd_vs_fem.catalogue import CASES
from pbd_vs_fem.comparisons.outputs import reproduction_page
from pbd_vs_fem.comparisons.studies import reproduction as rp
from pbd_vs_fem.comparisons.studies.reproduction.variants import with_da
from pbd_vs_fem.pbd import rules

POISSON = {"shear_square_poisson", "shear_square_poisson_2g", "astm_square_poisson", "astm_square_poisson_2g",
           "astm_rect_centred_cn5_poisson"}


def test_each_form_but_the_default_is_a_variant_of_every_poisson_case():
    assert [n for n in rp.VARIANTS if n.startswith("da ")] == ["da sign"]
    changed = rp.variant_cases(rp.VARIANTS["da sign"], CASES)
    assert set(changed) == POISSON == {n for n, c in CASES.items() if rules.lookup(c.rule).lateral}
    assert all(c.rule.da == "sign" and c.rule.K == CASES[n].rule.K for n, c in changed.items())
    assert with_da(CASES["shear_square"], "sign") is None


def test_under_the_sign_form_figs_4_6_stay_partly_and_figs_28_29_are_reproduced():
    """Figs. 4-6: j=133 goes down further (-1.94 against -1.22 at step 100)
    but j=4 still goes down (-0.017), so the claim stays "partly": no odd
    form of da lifts the row next to the held one. Figs. 28-29: 22 columns
    cross the centre line by step 160 (none under the default), so the
    claim is reproduced; Fig. 28's interpenetration stays."""
    res = rp.reproduce(cases=["shear_square_poisson", "astm_rect_centred_cn5_poisson"], readings=["default"],
                       progress=False, jobs=1, pair_study=False, variants=["da sign"])
    base = {(v.case, v.claim.quote): v for v in res.verdicts}
    got = {(v.case, v.claim.quote): v for name, v in res.variants if name == "da sign"}
    assert set(got) == set(base)
    fig4 = [k for k in got if got[k].claim.figure == "Figs. 4-6"]
    (k,) = fig4
    assert base[k].verdict == got[k].verdict == "partly"
    assert got[k].values[0] < base[k].values[0] < 0 and got[k].values[1] < 0
    (k28,) = [k for k in got if got[k].claim.figure == "Figs. 28-29"]
    assert base[k28].verdict == "partly" and got[k28].verdict == "reproduced"
    assert base[k28].values[0] == 0 and got[k28].values[0] >= 1
    rows = [dict(zip(reproduction_page.CSV_COLUMNS, r)) for r in reproduction_page.csv_rows(res)]
    fig28 = [r for r in rows if r["figure"] == "Figs. 28-29"]
    assert fig28 and all("varied, da's form in the Poisson rule" in r["unstated"] and r["unstated"].count(": reproduced")
                         for r in fig28)
    changed = [r for r in reproduction_page.variant_rows(res) if r[5] != r[7]]
    assert [(r[2], r[3]) for r in changed] == [("astm_rect_centred_cn5_poisson", "Figs. 28-29")]
