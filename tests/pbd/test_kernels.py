"""The fused numba kernels (pbd/fast/: distance weights, fracture, the
elastic rule, the pseudo-energies) against the scipy path, their plain
twin: every catalogue case the kernels step and the rule variants the
catalogue does not hold, the same positions and PE2 to 1e-12, PE1 to
1e-12 of its largest value (a sum of squared stretches: its rounding
scales with it), the same broken bonds at the same steps.

The kernels sum in the scipy path's order; distance weights take
sqrt(x^2 + y^2) where scipy takes hypot (an ulp apart), and numpy's
`add.reduceat` groups their row sums differently: the drifting literal
k = 5 variants amplify such differences step after step, still well
inside 1e-12 over the steps run here.

Each test builds its models with the catalogue's own read-only arrays, so
that the kernels compile for the signatures a user's run compiles (a
writable copy of the reference positions is another specialisation, and
numba's first compile of a fracture kernel takes tens of seconds)."""

import dataclasses

import numpy as np
import pytest

pytest.importorskip("numba", reason="numba is not installed (the [fast] extra)")

from pbd_vs_fem.case import Fracture, LeaderRegion, Lattice, Neighbours, Program, Rule
from pbd_vs_fem.catalogue import CASES
from pbd_vs_fem.geometry import Box, Rectangle
from pbd_vs_fem.pbd import Bonds, Engine, build_model, energy, rules, run
from pbd_vs_fem.pbd.fast import kernels

from pbd_helpers import tensile

TOL = 1e-12

#: Steps each catalogue case is run for: its loading (150 for the ASTM
#: cases) and a few relaxation steps, not its 2500 relaxation steps.
STEPS = 170

#: Fracture cases whose catalogue threshold no bond reaches within the
#: steps run here (shear_square_fracture and the k = 5 tensile case reach it
#: at no step at all: their longest bonds stay near 2.2 and 3.5; the k = 5
#: ASTM case first breaks at step 880): run with a threshold their bonds do
#: reach, so that the fracture path is exercised.
LOWER_THRESHOLD = {
    "shear_square_fracture": 2.0,
    "tensile_rect_centred_cn5_fracture": 3.4,
    "astm_rect_centred_cn5_fracture": 3.8,
}


def _has_kernel(case) -> bool:
    """Whether the kernels step `case`: distance weights, fracture, the
    linear elastic rule (the uniform rules without fracture step on scipy's
    CSR product on either backend; the finite-strain elastic rule on numpy)."""
    kind = rules.lookup(case.rule)
    energy_ = rules.elastic_model(case.rule)
    if energy_ is not None and energy_.finite_strain:
        return False
    return kind.weights != "uniform" or case.fracture is not None


def _both(case, steps, every=10, **kw):
    """The model, its numba run and its scipy run."""
    m = build_model(case)
    a = run(m, steps=steps, every=every, backend="numba", progress=False, **kw)
    b = run(m, steps=steps, every=every, backend="scipy", progress=False, **kw)
    return m, a, b


def _assert_same(a, b):
    assert np.array_equal(a.steps, b.steps)
    for f in ("positions", "pe1", "pe2"):
        d = np.abs(getattr(a, f) - getattr(b, f)).max()
        scale = max(1.0, np.abs(b.pe1).max()) if f == "pe1" else 1.0
        assert d <= TOL * scale, (f, d)
    assert np.array_equal(a.broken, b.broken)
    assert np.array_equal(a.state.broken, b.state.broken)
    assert np.array_equal(a.break_step, b.break_step)


def _stepped_by_a_kernel(m):
    """The numba backend takes a compiled step for model `m` (so that the
    comparison is not scipy against itself)."""
    return Engine(m, backend="numba").kernel is not None


@pytest.mark.parametrize("name", [n for n in CASES if _has_kernel(CASES[n])])
def test_catalogue_case_same_trajectory_on_both_backends(name):
    case = CASES[name]
    if name in LOWER_THRESHOLD:
        case = dataclasses.replace(case, fracture=dataclasses.replace(case.fracture, first_shell=LOWER_THRESHOLD[name]))
    m, a, b = _both(case, min(case.steps, STEPS))
    assert _stepped_by_a_kernel(m)
    _assert_same(a, b)
    # the run moved, and fracture cases broke bonds on both paths
    assert np.abs(a.positions[-1] - m.reference).max() > 0.1
    if case.fracture is not None:
        assert a.broken[-1] > 0


VARIANTS = {
    "distance_weighted": dict(rule=Rule("distance_weighted")),
    "distance_weighted_literal_k5": dict(neighbours=Neighbours(k=5), rule=Rule("distance_weighted", anchored=False)),
    "distance_weighted_honeycomb": dict(lattice=Lattice("honeycomb"), rule=Rule("distance_weighted")),
    "distance_weighted_2nd_fracture": dict(
        neighbours=Neighbours(second_shell=True), rule=Rule("distance_weighted"),
        fracture=Fracture(1.15, second_shell=1.6, s=0.8),
    ),
    "literal_fracture_plastic": dict(rule=Rule(anchored=False), neighbours=Neighbours(k=5), fracture=Fracture(1.15, s=0.7)),
    "poisson_fracture": dict(rule=Rule("poisson", K=0.2), fracture=Fracture(1.15, s=1.3)),
    "literal_poisson_hexagonal_fracture": dict(lattice=Lattice("hexagonal"), rule=Rule("poisson", K=0.3, anchored=False),
                                               fracture=Fracture(1.1)),
    "distance_weighted_fracture_s0": dict(rule=Rule("distance_weighted"), fracture=Fracture(1.15, s=0.0)),
}


@pytest.mark.parametrize("name", list(VARIANTS))
def test_rule_variants_same_trajectory(name):
    case = tensile(v=(0.3, 0.1), ramp=8, steps=20, **VARIANTS[name])
    m, a, b = _both(case, 20, every=1)
    assert _stepped_by_a_kernel(m)
    _assert_same(a, b)
    if case.fracture is not None:
        assert a.broken[-1] > 0


def test_release_and_relaxation_stop_agree():
    """A grip released mid-run, then the relaxation's stop on max PE2 (the
    kernels' own measure on the numba backend): the same steps, the same
    trajectory."""
    c = tensile(steps=300, relax_tol=3e-3, rule=Rule("distance_weighted"))
    regions = (c.leaders[0], dataclasses.replace(c.leaders[1], release_step=15))
    case = dataclasses.replace(c, leaders=regions)
    m, a, b = _both(case, 300, every=5)
    assert _stepped_by_a_kernel(m)
    _assert_same(a, b)
    assert a.converged and b.converged and a.steps[-1] < 300


def test_no_followers_and_single_site():
    everyone = tensile(steps=5, rule=Rule("distance_weighted"))
    everyone = dataclasses.replace(everyone, leaders=(LeaderRegion("all", Box(), Program((0.2, 0.1), 5)),))
    m, a, b = _both(everyone, 5, every=1)
    _assert_same(a, b)
    assert len(m.follower) == 0
    # every site is a leader: the body translates, the frame with it
    assert np.abs(a.positions[-1] - (m.reference + [1.0, 0.5])).max() < 1e-12
    one = dataclasses.replace(everyone, shape=Rectangle(0.4, 0.4))
    m, a, b = _both(one, 5, every=1)
    assert m.n_body == 1 and m.n_frame > 0
    _assert_same(a, b)


def test_an_unknown_backend_is_refused():
    m = build_model(tensile(fracture=Fracture(3.0)))
    with pytest.raises(ValueError, match="backend"):
        Engine(m, backend="cuda")


@pytest.mark.parametrize("rule", [Rule("elastic"), Rule("elastic", nu=-0.4, plane="strain", damping=0.7)],
                         ids=["default", "auxetic_strain_damped"])
def test_elastic_kernel_same_trajectory(rule):
    case = tensile(rule=rule, v=(0.3, 0.1), steps=25)
    m, a, b = _both(case, 25, every=1)
    assert _stepped_by_a_kernel(m)
    _assert_same(a, b)
    assert np.abs(a.positions[-1] - m.reference).max() > 0.1


#: Cases whose options the kernels do not implement (the numba backend
#: must step them as scipy does, by leaving them to it or otherwise).
UNKNOWN_OPTIONS = {
    "elastic_fracture": dict(rule=Rule("elastic"), fracture=Fracture(1.2)),
    "elastic_roller": dict(rule=Rule("elastic"), constrain="x"),
    "roller": dict(rule=Rule("distance_weighted"), constrain="x"),
    "manhattan": dict(fracture=Fracture(1.2, distance="manhattan")),
    "reference_fictitious": dict(rule=Rule("distance_weighted"), fracture=Fracture(1.1, fictitious="reference", s=0.8)),
    "leader_bonds_kept": dict(fracture=Fracture(1.1, leader_bonds=False)),
}


@pytest.mark.parametrize("name", list(UNKNOWN_OPTIONS))
def test_options_the_kernels_do_not_implement_step_as_on_scipy(name):
    kw = dict(UNKNOWN_OPTIONS[name])
    constrain = kw.pop("constrain", None)
    case = tensile(v=(0.4, 0.1), ramp=8, steps=12, **kw)
    if constrain is not None:
        case = dataclasses.replace(case, leaders=(case.leaders[0], dataclasses.replace(case.leaders[1], constrain=constrain)))
    m, a, b = _both(case, 12, every=1)
    _assert_same(a, b)
    assert np.abs(a.positions[-1] - m.reference).max() > 0.1
    if case.fracture is not None:
        assert a.broken[-1] > 0


def test_parallel_kernels_same_trajectory(monkeypatch):
    """The parallel kernels (taken from `PARALLEL_MIN_SITES` sites on, here
    from 0): distance weights, fracture with either weight, the elastic rule
    and the pseudo-energies, against scipy."""
    monkeypatch.setattr(kernels, "PARALLEL_MIN_SITES", 0)
    for kw in (dict(rule=Rule("distance_weighted")), dict(fracture=Fracture(1.1)),
               dict(rule=Rule("distance_weighted"), fracture=Fracture(1.1, s=0.8)), dict(rule=Rule("elastic"))):
        m, a, b = _both(tensile(lattice=Lattice("hexagonal"), w=24.0, h=12.0, v=(0.4, 0.1), steps=20, **kw), 20, every=2)
        assert _stepped_by_a_kernel(m)
        _assert_same(a, b)
        if "fracture" in kw:
            assert a.broken[-1] > 0


def test_pe_kernels_match_energy_module():
    m = build_model(tensile(fracture=Fracture(1.1)))
    rng = np.random.default_rng(0)
    x = m.reference + rng.normal(scale=0.2, size=m.reference.shape)
    broken = rng.random(m.neighbours.nnz) < 0.3
    assert np.abs(kernels.positions_pe1(m, x, broken) - energy.pe1(m, x, broken)).max() <= TOL
    u0 = (x - m.reference).T.copy()
    u1 = u0 + rng.normal(size=u0.shape)
    assert np.abs(kernels.displacement_pe2(u0, u1) - energy.pe2(u0.T, u1.T)).max() <= TOL
    assert abs(kernels.displacement_max_pe2(u0, u1) - energy.pe2(u0.T, u1.T).max()) <= TOL


def test_numba_loads_on_first_use_not_on_import():
    import os
    import subprocess
    import sys
    from pathlib import Path

    root = str(Path(__file__).resolve().parents[2])
    env = dict(os.environ, PYTHONPATH=root + os.pathsep + os.environ.get("PYTHONPATH", ""))
    code = "import sys, pbd_vs_fem.pbd, pbd_vs_fem.comparisons; print('numba' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True, env=env).stdout.strip()
    assert out == "False"


def test_auto_backend_on_a_large_body_steps_as_scipy():
    """At a size where 'auto' may take the kernels (2.4e4 sites), distance
    weights and fracture: the scipy trajectory."""
    case = tensile(lattice=Lattice("square", a=0.05), steps=4)
    for kw in (dict(rule=Rule("distance_weighted")), dict(fracture=Fracture(0.051))):
        m = build_model(dataclasses.replace(case, **kw))
        a = run(m, steps=4, every=2, backend="auto", progress=False)
        b = run(m, steps=4, every=2, backend="scipy", progress=False)
        _assert_same(a, b)


def test_elastic_kernel_on_an_operator_in_any_order_steps_as_scipy():
    """`ElasticStepper` reads the step operator's 2 x 2 blocks from a CSR
    matrix in canonical order or not (entries shuffled): either way the
    step is the scipy engine's."""
    import scipy.sparse as sp

    m = build_model(tensile(w=12.0, h=7.0, rule=Rule("elastic", nu=0.2)))
    plain = Engine(m, backend="scipy")
    coo = plain.A.tocoo()
    perm = np.random.default_rng(1).permutation(coo.nnz)
    shuffled = sp.csr_matrix((coo.data[perm], (coo.row[perm], coo.col[perm])), shape=plain.A.shape)
    shuffled.has_sorted_indices = False
    u = np.random.default_rng(2).normal(scale=0.1, size=(2, m.n_sites))
    want = np.empty_like(u)
    plain.advance(u.copy(), want, 4, Bonds.of(m))
    for A in (plain.A, shuffled):
        e = Engine(m, backend="numba")
        e.kernel = kernels.ElasticStepper(m, A, plain.source)
        got = np.empty_like(u)
        e.advance(u.copy(), got, 4, Bonds.of(m))
        assert np.abs(got - want).max() <= TOL


@pytest.mark.parametrize("rule", ["barycentre", "distance_weighted"])
def test_fracture_kernel_decides_bonds_at_the_threshold_as_the_plain_rule(rule):
    """Bonds within rounding of the threshold (second shell 0.999 of the
    first, thresholds at the diagonals' length), far from the origin (rigid
    offsets of 1e4 and 1e6 widen every rounding margin) and shaken: the
    kernel breaks a bond exactly where the plain rule (`fracture.newly_broken`,
    the scipy engine) does, outside a band of a few ulps of the displacements
    around the threshold, where the two lengths (hypot against a square root)
    may round either way; the rows none of whose bonds lies in that band
    step as on scipy."""
    from pbd_vs_fem.pbd import fracture

    case = tensile(w=14.0, h=9.0, neighbours=Neighbours(second_shell=True), rule=Rule(rule),
                   fracture=Fracture(1.0, second_shell=np.sqrt(2.0)))
    m = build_model(case)
    nbh = m.neighbours
    rng = np.random.default_rng(3)
    t = 1
    lead = m.leaders_at(t)
    thr = fracture.thresholds(m)
    rows = np.repeat(np.arange(m.n_body), np.diff(np.asarray(nbh.indptr, np.int64)))
    decided, counts = [], np.zeros(2, int)
    for offset, noise in ((0.0, 1e-15), (1e4, 1e-11), (1e6, 1e-9), (0.0, 0.05)):
        u = offset + rng.normal(scale=noise, size=(2, m.n_sites))
        disp = np.full((len(case.leaders), 2), offset)
        ui = u.copy()
        ui[:, np.flatnonzero(lead)] = offset
        length = fracture.bond_distance(nbh, ui.T)
        band = 16 * np.finfo(float).eps * (1.0 + abs(offset))
        unsure = np.abs(length - thr) <= band
        unsure |= np.isin(np.arange(nbh.nnz), nbh.partner[unsure])
        res = []
        for backend in ("numba", "scipy"):
            e = Engine(m, backend=backend)
            out = np.empty_like(u)
            bonds = Bonds.of(m)
            e.advance(u.copy(), out, t, bonds, disp=disp)
            res.append((out, bonds.broken.copy()))
        (o_fast, b_fast), (o_plain, b_plain) = res
        assert np.array_equal(b_fast[~unsure], b_plain[~unsure])
        counts += [b_plain[~unsure].sum(), (~b_plain[~unsure]).sum()]
        sure_rows = np.setdiff1d(np.flatnonzero(~lead[: m.n_body]), rows[unsure])
        assert np.abs(o_fast[:, sure_rows] - o_plain[:, sure_rows]).max(initial=0.0) <= TOL * (1.0 + abs(offset))
        decided.append(len(sure_rows))
    assert max(decided) > 0.5 * m.n_body  # the shaken body: most rows hold no bond at the threshold
    assert (counts > 0).all()  # the thresholds decide: bonds outside the band break and stay
