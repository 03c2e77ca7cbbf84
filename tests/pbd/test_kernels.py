"""The fused numba kernels against the scipy path (the reference): every
catalogue case and the rule variants the catalogue does not hold, same
positions and PE2 to 1e-12, PE1 to 1e-12 of its largest value (a sum of
squared stretches: its rounding scales with it), same broken bonds.

The fracture kernel's barycentre and Poisson rows sum in the scipy path's
order and agree bit for bit (the uniform rules without fracture have no
kernel: scipy's product steps them as fast). Distance weights take sqrt(x^2 + y^2) where scipy takes
hypot (an ulp apart), and numpy's `add.reduceat` groups their row sums
differently (first term, then the rest): the drifting literal k = 5
variants amplify such differences step after step."""

import dataclasses

import numpy as np
import pytest

pytest.importorskip("numba", reason="numba is not installed (the [fast] extra)")

from pbd_vs_fem.case import Fracture, LeaderRegion, Lattice, Neighbours, Program, Rule
from pbd_vs_fem.catalogue import CASES
from pbd_vs_fem.geometry import Box, Rectangle
from pbd_vs_fem.pbd import Engine, build_model, rules, run
from pbd_vs_fem.pbd.fast import elastic_step, kernels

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


def _both(case, steps, every=10, **kw):
    """The numba run (serial kernels at these sizes), the scipy run; the
    parallel kernels' run is held to the serial one bit for bit (the same
    code, the same summation order per row)."""
    m = build_model(case)
    assert m.n_sites < kernels.PARALLEL_MIN_SITES
    a = run(m, steps=steps, every=every, backend="numba", progress=False, **kw)
    b = run(m, steps=steps, every=every, backend="scipy", progress=False, **kw)
    saved = kernels.PARALLEL_MIN_SITES
    kernels.PARALLEL_MIN_SITES = 0
    try:
        p = run(m, steps=steps, every=every, backend="numba", progress=False, **kw)
    finally:
        kernels.PARALLEL_MIN_SITES = saved
    for f in ("steps", "positions", "pe1", "pe2", "broken", "break_step"):
        assert np.array_equal(getattr(p, f), getattr(a, f)), f
    assert np.array_equal(p.state.broken, a.state.broken)
    return m, a, b


def _assert_same(a, b):
    assert np.array_equal(a.steps, b.steps)
    for f in ("positions", "pe1", "pe2"):
        d = np.abs(getattr(a, f) - getattr(b, f)).max()
        scale = max(1.0, np.abs(b.pe1).max()) if f == "pe1" else 1.0
        assert d <= TOL * scale, (f, d)
    assert np.array_equal(a.broken, b.broken)
    assert np.array_equal(a.state.broken, b.state.broken)
    # the step each bond broke at (the fracture kernel writes it as it breaks the bond)
    assert np.array_equal(a.break_step, b.break_step)


def _finite_strain(case) -> bool:
    """The elastic rule on a finite-strain energy: no kernel, both backends
    are its numpy step."""
    energy = rules.elastic_model(case.rule)
    return energy is not None and energy.finite_strain


@pytest.mark.parametrize("name", [n for n in CASES if not _finite_strain(CASES[n])])
def test_catalogue_case_same_trajectory_on_both_backends(name):
    case = CASES[name]
    if name in LOWER_THRESHOLD:
        case = dataclasses.replace(case, fracture=dataclasses.replace(case.fracture, first_shell=LOWER_THRESHOLD[name]))
    m, a, b = _both(case, min(case.steps, STEPS))
    # every catalogue case but the uniform rules' without fracture (scipy
    # steps those as fast) has its kernel (the elastic rule: `ElasticStepper`)
    uniform = rules.lookup(case.rule).weights == "uniform" and case.fracture is None
    assert kernels.covers(case) != uniform
    assert (Engine(m, backend="numba").kernel is None) == uniform
    _assert_same(a, b)
    # the run moved, and fracture cases broke bonds on both paths
    assert np.abs(a.positions[-1] - m.reference).max() > 0.1
    if case.fracture is not None:
        assert a.broken[-1] > 0


VARIANTS = {
    "literal_k5": dict(neighbours=Neighbours(k=5), rule=Rule(anchored=False)),
    "literal_poisson_hexagonal": dict(lattice=Lattice("hexagonal"), rule=Rule("poisson", K=0.3, anchored=False)),
    "distance_weighted": dict(rule=Rule("distance_weighted")),
    "distance_weighted_literal_k5": dict(neighbours=Neighbours(k=5), rule=Rule("distance_weighted", anchored=False)),
    "distance_weighted_2nd_fracture": dict(
        neighbours=Neighbours(second_shell=True), rule=Rule("distance_weighted"),
        fracture=Fracture(1.15, second_shell=1.6, s=0.8),
    ),
    "literal_fracture_plastic": dict(rule=Rule(anchored=False), neighbours=Neighbours(k=5), fracture=Fracture(1.15, s=0.7)),
    "poisson_fracture": dict(rule=Rule("poisson", K=0.2), fracture=Fracture(1.15, s=1.3)),
    "distance_weighted_fracture_s0": dict(rule=Rule("distance_weighted"), fracture=Fracture(1.15, s=0.0)),
}


@pytest.mark.parametrize("name", list(VARIANTS))
def test_rule_variants_same_trajectory(name):
    kw = VARIANTS[name]
    case = tensile(v=(0.3, 0.1), ramp=8, steps=20, **kw)
    m, a, b = _both(case, 20, every=1)
    uniform = rules.lookup(case.rule).weights == "uniform" and case.fracture is None
    assert (Engine(m, backend="numba").kernel is None) == uniform
    _assert_same(a, b)
    if case.fracture is not None:
        assert a.broken[-1] > 0


def test_release_and_relaxation_stop_agree():
    c = tensile(steps=300, relax_tol=3e-3)
    regions = (c.leaders[0], dataclasses.replace(c.leaders[1], release_step=15))
    case = dataclasses.replace(c, leaders=regions)
    m, a, b = _both(case, 300, every=5)
    _assert_same(a, b)
    assert a.converged and b.converged and a.steps[-1] < 300


def test_no_followers_and_single_site():
    everyone = tensile(steps=5)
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


def test_uncovered_cases_fall_back_to_scipy():
    m = build_model(tensile())
    assert Engine(m, backend="scipy").kernel is None
    # a broken bond whose reverse bond is intact: left to the scipy path
    mf = build_model(tensile(fracture=Fracture(3.0)))
    broken = np.zeros(mf.neighbours.nnz, bool)
    broken[np.flatnonzero(mf.neighbours.partner >= 0)[0]] = True
    assert Engine(mf, broken, backend="numba").kernel is None
    assert Engine(mf, backend="numba").kernel is not None
    with pytest.raises(ValueError, match="backend"):
        Engine(m, backend="cuda")


def test_elastic_kernel_same_trajectory_and_fracture_left_to_scipy():
    for rule in (Rule("elastic"), Rule("elastic", nu=-0.4, plane="strain", damping=0.7)):
        case = tensile(rule=rule, v=(0.3, 0.1), steps=25)
        m, a, b = _both(case, 25, every=1)
        assert isinstance(Engine(m, backend="numba").kernel, kernels.ElasticStepper)
        _assert_same(a, b)
        assert np.abs(a.positions[-1] - m.reference).max() > 0.1
    # elastic with fracture (its operator is rebuilt as bonds break): scipy
    broken = build_model(tensile(rule=Rule("elastic"), fracture=Fracture(1.2)))
    assert Engine(broken, backend="numba").kernel is None


def test_roller_grips_are_left_to_scipy():
    elastic = build_model(dataclasses.replace(
        tensile(rule=Rule("elastic")), leaders=(dataclasses.replace(tensile().leaders[0], constrain="x"), tensile().leaders[1])))
    assert Engine(elastic, backend="numba").kernel is None
    c = tensile(steps=8)
    roller = dataclasses.replace(c, leaders=(dataclasses.replace(c.leaders[0], constrain="x"), c.leaders[1]))
    m, a, b = _both(roller, 8, every=1)
    assert Engine(m, backend="numba").kernel is None
    _assert_same(a, b)


def test_a_case_option_the_kernels_do_not_know_is_left_to_scipy():
    @dataclasses.dataclass(frozen=True)
    class Rule(dataclasses.make_dataclass("R", [("name", str), ("K", float), ("anchored", bool), ("damping", float, 0.0)], frozen=True)):
        pass

    assert kernels._at_defaults(Rule("barycentre", 0.0, True))
    assert not kernels._at_defaults(Rule("barycentre", 0.0, True, 0.5))


def test_pe_kernels_match_energy_module():
    from pbd_vs_fem.pbd import energy

    m = build_model(tensile(fracture=Fracture(1.1)))
    rng = np.random.default_rng(0)
    x = m.reference + rng.normal(scale=0.2, size=m.reference.shape)
    broken = rng.random(m.neighbours.nnz) < 0.3
    assert np.abs(kernels.positions_pe1(m, x, broken) - energy.pe1(m, x, broken)).max() <= TOL
    u0 = (x - m.reference).T.copy()
    u1 = u0 + rng.normal(size=u0.shape)
    assert np.abs(kernels.displacement_pe2(u0, u1) - energy.pe2(u0.T, u1.T)).max() <= TOL
    assert abs(kernels.max_pe2(u0, u1) - energy.pe2(u0.T, u1.T).max()) <= TOL


def test_numba_loads_on_first_use_not_on_import():
    import subprocess
    import sys

    import os
    from pathlib import Path

    root = str(Path(__file__).resolve().parents[2])
    env = dict(os.environ, PYTHONPATH=root + os.pathsep + os.environ.get("PYTHONPATH", ""))
    code = "import sys, pbd_vs_fem.pbd, pbd_vs_fem.comparisons; print('numba' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True, env=env).stdout.strip()
    assert out == "False"


def test_auto_backend_takes_the_kernels_from_the_size_where_they_win():
    from pbd_vs_fem.pbd import engine

    dist = Rule("distance_weighted")
    small = build_model(tensile(steps=4, rule=dist))
    assert small.n_sites < engine.KERNEL_MIN_SITES
    assert Engine(small).kernel is None and Engine(small, backend="numba").kernel is not None
    case = tensile(lattice=Lattice("square", a=0.05), steps=4)
    big = build_model(case)
    assert engine.KERNEL_MIN_SITES <= big.n_sites
    # the uniform rules have no kernel without fracture; distance weights and fracture take theirs
    assert Engine(big).kernel is None and Engine(big, backend="numba").kernel is None
    assert Engine(dataclasses.replace(big, case=dataclasses.replace(case, rule=dist))).kernel is not None
    frac = dataclasses.replace(big, case=dataclasses.replace(case, fracture=Fracture(3.0)))
    assert Engine(frac).kernel is not None


def test_elastic_blocks_fast_path_equals_the_general_one():
    import scipy.sparse as sp

    m = build_model(tensile(rule=Rule("elastic"), fracture=Fracture(1.2)))
    e = Engine(m, backend="scipy")
    fast = kernels._blocks_of_canonical(e.A.tocsr(), m.n_body, m.n_sites)
    assert fast is not None
    # the general path (a sort of the coordinates) on a shuffled copy
    coo = e.A.tocoo()
    perm = np.random.default_rng(1).permutation(coo.nnz)
    shuffled = sp.csr_matrix((coo.data[perm], (coo.row[perm], coo.col[perm])), shape=e.A.shape)
    shuffled.has_sorted_indices = False
    assert kernels._blocks_of_canonical(shuffled, m.n_body, m.n_sites) is None
    slow = kernels._blocks_general(shuffled, m.n_body, m.n_sites)
    for a, b in zip(fast, slow):
        assert np.array_equal(a, b)


@pytest.mark.parametrize("rule", ["barycentre", "distance_weighted"])
def test_fracture_short_bond_test_decides_as_the_full_check(rule):
    """The fracture kernel skips the full check (square root, shell, reverse
    bond) of a bond provably shorter than its threshold; turned off (an
    infinite bond bound), the kernel must give the same bonds and positions.
    Bonds sit within rounding of the threshold (second shell 0.999 of the
    first and thresholds at the diagonals' length), far from the origin
    (rigid offsets of 1e4 and 1e6 widen every rounding margin: there a bond
    and its reverse differ by rounding across the threshold) and shaken."""
    case = tensile(w=14.0, h=9.0, neighbours=Neighbours(second_shell=True), rule=Rule(rule),
                   fracture=Fracture(1.0, second_shell=np.sqrt(2.0)))
    m = build_model(case)
    rng = np.random.default_rng(3)
    lead = np.zeros(m.n_body, np.uint8)
    lead[: m.n_body // 7] = 1
    for offset, noise in ((0.0, 1e-15), (1e4, 1e-11), (1e6, 1e-9), (0.0, 0.05)):
        u = offset + rng.normal(scale=noise, size=(2, m.n_sites))
        res = []
        for l1 in (None, np.inf):
            broken = np.zeros(m.neighbours.nnz, bool)
            st = kernels.stepper(m, broken).__self__
            assert st.l1 == pytest.approx(2.0)  # the second shell's diagonals
            if l1 is not None:
                st.l1 = l1
            out = np.empty_like(u)
            n = st.call(u, out, lead)
            res.append((n, broken, out))
        (n0, b0, o0), (n1, b1, o1) = res
        assert n0 == n1 and np.array_equal(b0, b1) and np.array_equal(o0, o1)
        assert 0 < b0.sum() < len(b0)  # the thresholds decide: some bonds break, not all


def test_elastic_block_classes_rebuild_every_row_and_step_bit_for_bit(monkeypatch):
    m = build_model(tensile(w=12.0, h=7.0, rule=Rule("elastic", nu=0.2)))
    e = Engine(m, backend="scipy")
    bptr, bcol, blk = kernels.elastic_blocks(e.A, m.n_body, m.n_sites)
    cls, cptr, cblk = kernels.block_classes(bptr, blk)
    # a uniform lattice and material: few classes (corners, edges, interior)
    assert len(cptr) - 1 <= 0.25 * m.n_body
    deg = np.diff(bptr)
    rows = np.repeat(np.arange(m.n_body), deg)
    pos = np.arange(len(blk)) - bptr[rows]
    assert np.array_equal(np.diff(cptr)[cls], deg)
    assert np.array_equal(cblk[cptr[cls[rows]] + pos], blk)
    # one changed word in one row: that row leaves its class, the others keep theirs
    blk2 = blk.copy()
    j = int(np.argmax(deg))
    blk2[bptr[j] + 1, 1, 0] = np.nextafter(blk2[bptr[j] + 1, 1, 0], np.inf)
    cls2, cptr2, cblk2 = kernels.block_classes(bptr, blk2)
    assert np.array_equal(cblk2[cptr2[cls2[rows]] + pos], blk2)
    assert np.sum(cls2 == cls2[j]) == 1
    # the class kernel and the block kernel: the same step, bit for bit
    u = np.random.default_rng(2).normal(size=(2, m.n_sites))
    lead = np.zeros(m.n_body, np.uint8)
    lead[:5] = 1
    outs = []
    for share in (0.25, 0.0):
        monkeypatch.setattr(elastic_step, "CLASS_SHARE", share)
        st = kernels.ElasticStepper(m, e.A, e.source)
        assert (st.classes is None) == (share == 0.0)
        out = np.empty_like(u)
        st(u, out, lead)
        outs.append(out)
    assert np.array_equal(outs[0], outs[1])
