"""The kernels' runs (`kernels.find_runs`): rows whose neighbours sit at the
same index offsets, stepped without the neighbour list. A run must hold
exactly the rows it claims, an irregular row must fall out of it, and the
run kernels must give the CSR path's step bit for bit (the same arithmetic
in the same order per row), fracture included (the same bonds break at the
same steps where they break inside a run)."""

import dataclasses

import numpy as np
import pytest

pytest.importorskip("numba", reason="numba is not installed (the [fast] extra)")

from pbd_vs_fem.case import Fracture, Lattice, Rule
from pbd_vs_fem.pbd import build_model, run
from pbd_vs_fem.pbd.fast import fracture as fracture_kernels
from pbd_vs_fem.pbd.fast import kernels

from pbd_helpers import tensile

KINDS = np.array(kernels.RUN_KINDS, dtype=np.int64)


def _runs(indptr, indices, nb, max_rows=4096, kinds=KINDS, n_sites=None):
    n_sites = int(np.max(indices)) + 1 if n_sites is None else n_sites
    return kernels.find_runs(kernels._unsigned(np.asarray(indptr, np.int64)), kernels._unsigned(indices), nb, n_sites,
                             kinds, kernels.RUN_MIN_ROWS, max_rows)


def _check_segments(indptr, indices, nb, seg, spat, sper, roff, max_rows, n_sites=None):
    """The segments partition the rows; in a run of period P, row
    j0 + P i + r's bond q points to j + the run's offset r d + q; no
    segment is longer than max_rows; in a run of period 2 every row's
    candidates of the other phase (j + the other phase's offsets, which
    its kernel reads too) are sites, 0 <= k < n_sites. Returns the rows in
    runs, and their periods."""
    n_sites = int(np.max(indices)) + 1 if n_sites is None else n_sites
    indptr = np.asarray(indptr, np.int64)
    assert seg[0] == 0 and seg[-1] == nb and np.all(np.diff(seg) > 0)
    assert np.all(np.diff(seg) <= max_rows)
    in_run = np.zeros(nb, bool)
    period = np.zeros(nb, np.int64)
    for s, p in enumerate(spat):
        j0, j1 = seg[s], seg[s + 1]
        if p < 0:
            assert sper[s] == 0
            continue
        P = sper[s]
        assert j1 - j0 >= kernels.RUN_MIN_ROWS and (j1 - j0) % P == 0
        d = indptr[j0 + 1] - indptr[j0]
        assert (d, P) in kernels.RUN_KINDS
        off = roff[p:p + P * d].view(np.int64).reshape(P, d)
        for j in range(j0, j1):
            assert indptr[j + 1] - indptr[j] == d
            assert np.array_equal(indices[indptr[j]:indptr[j + 1]].astype(np.int64), j + off[(j - j0) % P])
            other = j + off[(j - j0 + 1) % P]
            assert other.min() >= 0 and other.max() < n_sites
        in_run[j0:j1] = True
        period[j0:j1] = P
    return in_run, period


def _same(nbh, j, e):
    """Rows j and e: the same degree and offsets k - row."""
    ip = np.asarray(nbh.indptr, np.int64)
    return ip[j + 1] - ip[j] == ip[e + 1] - ip[e] and np.array_equal(
        nbh.indices[ip[j]:ip[j + 1]].astype(np.int64) - j, nbh.indices[ip[e]:ip[e + 1]].astype(np.int64) - e)


@pytest.mark.parametrize("kind, period, share", [("square", 1, 0.85), ("hexagonal", 1, 0.85), ("honeycomb", 2, 0.6)])
def test_runs_cover_exactly_the_rows_they_claim(kind, period, share):
    """x-major numbering: a column's inner rows share their offsets with the
    row before them (square and hexagonal), or with the row two before
    (honeycomb: a column alternates between the basis' two sites): most
    rows are in runs of that period."""
    m = build_model(tensile(Lattice(kind), w=30.0, h=24.0))
    nbh = m.neighbours
    for max_rows in (4096, 13):
        seg, spat, sper, roff = _runs(nbh.indptr, nbh.indices, m.n_body, max_rows, n_sites=m.n_sites)
        in_run, per = _check_segments(nbh.indptr, nbh.indices, m.n_body, seg, spat, sper, roff, max_rows, m.n_sites)
        assert in_run.mean() > share
        assert set(per[in_run]) == {period}
        # no row repeats the one before it where a run of period 2 runs
        if period == 2:
            assert not any(_same(nbh, j - 1, j) for j in range(seg[1], seg[2]) if in_run[j])
        # a run is as long as it can be: the row after it breaks its pattern (or the length cap stops it)
        for s in np.flatnonzero(spat >= 0):
            j1 = seg[s + 1]
            if j1 + 1 < m.n_body and j1 - seg[s] + sper[s] <= max_rows and spat[s + 1] < 0:
                assert not (_same(nbh, j1 - sper[s], j1) and _same(nbh, j1 + 1 - sper[s], j1 + 1))
    # no run kinds: CSR segments only, still a partition
    seg, spat, sper, roff = _runs(nbh.indptr, nbh.indices, m.n_body, 64, np.zeros((0, 2), np.int64))
    assert np.all(spat < 0) and len(roff) == 0
    _check_segments(nbh.indptr, nbh.indices, m.n_body, seg, spat, sper, roff, 64)
    # period 1 only: the honeycomb has no run
    seg, spat, sper, roff = _runs(nbh.indptr, nbh.indices, m.n_body, 4096, KINDS[KINDS[:, 1] == 1])
    assert (spat >= 0).any() == (period == 1)


def test_an_irregular_row_falls_out_of_its_run():
    """A synthetic list: 40 rows of offsets (-1, +1, -10, +10), then row 20's
    neighbours permuted and row 30 given a fifth neighbour. Rows 20 and 30
    take the CSR path, the runs stop before them and start after them; a
    stretch shorter than RUN_MIN_ROWS between two irregular rows is no run."""
    n = 40
    deg = np.full(n, 4)
    rows = [np.array([-1, 1, -10, 10]) + j + 100 for j in range(n)]
    rows[20] = rows[20][[1, 0, 2, 3]]
    rows[30] = np.append(rows[30], 7)
    rows[25] = rows[25] + np.array([0, 0, 0, 1])  # 25: another irregular row (21..24 too short for a run)
    deg = np.array([len(r) for r in rows])
    indptr = np.concatenate([[0], np.cumsum(deg)])
    indices = np.concatenate(rows).astype(np.int32)
    seg, spat, sper, roff = _runs(indptr, indices, n)
    in_run, per = _check_segments(indptr, indices, n, seg, spat, sper, roff, 4096)
    assert set(per[in_run]) == {1}
    # 21..24 and 26..29: 4 rows each, too short for a run
    assert np.array_equal(np.flatnonzero(~in_run), np.arange(20, 31))
    runs = [(seg[s], seg[s + 1]) for s in np.flatnonzero(spat >= 0)]
    assert runs == [(0, 20), (31, 40)]
    assert np.array_equal(roff[:4].view(np.int64), [99, 101, 90, 110])


def _alternating(n, a, b):
    """n rows of 3 bonds whose offsets alternate between a (even rows) and b."""
    rows = [np.array(a if j % 2 == 0 else b) + j for j in range(n)]
    return np.arange(0, 3 * n + 1, 3), np.concatenate(rows).astype(np.int32)


def test_a_period_2_run_reads_no_candidate_outside_the_arrays():
    """A row of a period-2 run also reads its bonds' candidates of the other
    phase (rows 2 i and 2 i + 1 of a run interleaved in one loop): a run
    ends one period early where its last row's would be n_sites or more,
    and does not start where its first row's would be negative."""
    a, b = (1, 50, 100), (50, 90, 2)
    indptr, indices = _alternating(40, a, b)
    top = int(indices.max())  # 38 + 100: row 39 reads 39 + 100 too
    for n_sites, runs in ((top + 1, [(0, 38)]), (top + 2, [(0, 40)])):
        seg, spat, sper, roff = _runs(indptr, indices, 40, n_sites=n_sites)
        _check_segments(indptr, indices, 40, seg, spat, sper, roff, 4096, n_sites)
        assert [(seg[s], seg[s + 1]) for s in np.flatnonzero(spat >= 0)] == runs
        assert set(sper[spat >= 0]) == {2}
    # row 1's bond to site 0 (offset -1): row 0 would read 0 - 1; the run starts at row 1, phases swapped
    indptr, indices = _alternating(40, a, (50, 90, -1))
    assert indices.min() == 0
    seg, spat, sper, roff = _runs(indptr, indices, 40, n_sites=200)
    _check_segments(indptr, indices, 40, seg, spat, sper, roff, 4096, 200)
    assert [(seg[s], seg[s + 1]) for s in np.flatnonzero(spat >= 0)] == [(1, 39)]
    assert np.array_equal(roff[:6].view(np.int64), [50, 90, -1, 1, 50, 100])


def _steppers(m, broken=None):
    """The run and the CSR steppers of model `m` (own broken flags each)."""
    nnz = m.neighbours.nnz
    b1 = np.zeros(nnz, bool) if broken is None else broken.copy()
    b2 = b1.copy()
    s1 = kernels.stepper(m, b1, np.full(nnz, -1, np.int32) if m.case.fracture else None)
    s2 = kernels.stepper(m, b2, np.full(nnz, -1, np.int32) if m.case.fracture else None, runs=False)
    assert (s1.__self__.spat >= 0).mean() > 0.3
    assert not (s2.__self__.spat >= 0).any()
    return s1, s2, b1, b2


#: The rules with a kernel without fracture (the uniform rules step on scipy's CSR product).
RULES = [Rule("distance_weighted"), Rule("distance_weighted", anchored=False)]


@pytest.mark.parametrize("kind", ["square", "hexagonal", "honeycomb"])
@pytest.mark.parametrize("parallel", [False, True])
def test_run_kernels_equal_the_csr_path_bit_for_bit(kind, parallel, monkeypatch):
    """Random displacements, leaders scattered through the runs (the lead
    mask is read per row inside a run): every rule's step with runs equals
    the CSR path's bit for bit, serial and parallel kernels."""
    monkeypatch.setattr(kernels, "PARALLEL_MIN_SITES", 0 if parallel else 10**12)
    base = build_model(tensile(Lattice(kind), w=26.0, h=22.0))
    rng = np.random.default_rng(7)
    u = rng.normal(scale=0.2, size=(2, base.n_sites))
    lead = (rng.random(base.n_body) < 0.1).astype(np.uint8)
    for rule in RULES:
        m = dataclasses.replace(base, case=dataclasses.replace(base.case, rule=rule))
        s1, s2, _, _ = _steppers(m)
        # the period-2 runs of a rule that reads the reference positions take them by coordinate
        assert s1.__self__.r2.shape == (2, m.n_sites if kind == "honeycomb" and rule.name == "distance_weighted" else 0)
        o1, o2 = np.full_like(u, np.nan), np.full_like(u, np.nan)
        s1(u, o1, lead)
        s2(u, o2, lead)
        assert np.array_equal(o1, o2), rule
        assert np.array_equal(o1[:, :m.n_body][:, lead == 1], u[:, :m.n_body][:, lead == 1])


def test_distance_run_with_a_collapsed_neighbourhood_votes_uniformly_as_the_csr_path():
    """Where every neighbour of a follower sits on it (zero weights), the
    run hands its rows to the CSR path, which votes uniformly."""
    m = build_model(tensile(w=26.0, h=22.0, rule=Rule("distance_weighted")))
    s1, s2, _, _ = _steppers(m)
    st = s1.__self__
    s = int(np.flatnonzero(st.spat >= 0)[3])
    j = int(st.seg[s] + 2)
    nbh = m.neighbours
    u = np.random.default_rng(1).normal(scale=0.05, size=(2, m.n_sites))
    ks = nbh.indices[nbh.indptr[j]:nbh.indptr[j + 1]]
    # x_k = x_j for every neighbour k of j, exactly (integer reference positions)
    u[:, j] = 0.0
    u[:, ks] = (m.reference[j] - m.reference[ks]).T
    lead = np.zeros(m.n_body, np.uint8)
    o1, o2 = np.empty_like(u), np.empty_like(u)
    s1(u, o1, lead)
    s2(u, o2, lead)
    assert np.isfinite(o1).all() and np.array_equal(o1, o2)
    assert np.allclose(o1[:, j], u[:, ks].mean(axis=1), rtol=0, atol=1e-15)


@pytest.mark.parametrize("kind", ["square", "hexagonal", "honeycomb"])
@pytest.mark.parametrize("rule", [Rule("barycentre"), Rule("distance_weighted"), Rule("poisson", K=0.3)],
                         ids=["barycentre", "distance_weighted", "poisson"])
def test_fracture_inside_runs_breaks_the_same_bonds_at_the_same_steps(kind, rule, monkeypatch):
    """A body pulled until bonds break in the middle of its columns (inside
    runs): stepped with runs and without, the same bonds break at the same
    steps and the positions agree bit for bit at every step, serial and
    parallel kernels; and the run kernels took most rows at the last step."""
    case = tensile(Lattice(kind), w=26.0, h=22.0, v=(0.6, 0.0), ramp=14, rule=rule, fracture=Fracture(1.03))
    m = build_model(case)
    u0 = np.zeros((2, m.n_sites))
    lead = m.leaders_at(1)[: m.n_body].astype(np.uint8)
    lidx = np.flatnonzero(lead)
    x0 = m.reference[: m.n_body]
    right = x0[:, 0] > x0[:, 0].max() - 1.0
    for parallel in (False, True):
        monkeypatch.setattr(kernels, "PARALLEL_MIN_SITES", 0 if parallel else 10**12)
        s1, s2, b1, b2 = _steppers(m)
        st1 = s1.__self__
        assert st1.r2.shape == (2, m.n_sites if kind == "honeycomb" else 0)
        in_run = np.repeat(st1.spat >= 0, np.diff(st1.seg))
        rows = np.repeat(np.arange(m.n_body), np.diff(np.asarray(m.neighbours.indptr, np.int64)))
        ua, ub = u0.copy(), u0.copy()
        oa, ob = np.empty_like(u0), np.empty_like(u0)
        broke_in_run = 0
        for t in range(1, 15):
            for uu in (ua, ub):
                uu[:, lidx] = 0.0
                uu[0, lidx[right[lidx]]] = 0.6 * t
            na = s1(ua, oa, lead, t)
            nb_ = s2(ub, ob, lead, t)
            assert na == nb_
            assert np.array_equal(b1, b2) and np.array_equal(oa, ob), t
            assert np.array_equal(st1.break_step, s2.__self__.break_step)
            broke_in_run += int((b1 & in_run[rows] & (st1.break_step == t)).sum())
            ua, oa = oa, ua
            ub, ob = ob, ub
        assert broke_in_run > 0  # bonds broke in run rows
        assert 0 < b1.sum() < 0.5 * len(b1)


def test_catalogue_fracture_run_takes_the_run_kernels():
    """A fracture run through the engine with the runs on and off: the same
    trajectory bit for bit (the trajectory test holds both to scipy)."""
    case = tensile(w=30.0, h=20.0, v=(0.5, 0.0), ramp=12, steps=20, fracture=Fracture(1.02))
    m = build_model(case)
    a = run(m, steps=20, every=2, backend="numba", progress=False)
    saved = kernels.RUN_KINDS
    try:
        kernels.RUN_KINDS = ()
        b = run(m, steps=20, every=2, backend="numba", progress=False)
    finally:
        kernels.RUN_KINDS = saved
    assert a.broken[-1] > 0
    for f in ("positions", "pe1", "pe2", "broken", "break_step"):
        assert np.array_equal(getattr(a, f), getattr(b, f)), f


def _tall(kind, fracture, jitter=0.0):
    """A narrow tall body, whose runs (columns) are longer than a fracture
    chunk (`fracture_kernels._CHUNK`), the reference positions moved by up to
    `jitter` (the lattice's bond vectors then no longer repeat)."""
    m = build_model(tensile(Lattice(kind), w=12.0, h=700.0, fracture=fracture))
    if jitter:
        r = m.reference + np.random.default_rng(3).uniform(-jitter, jitter, m.reference.shape)
        m = dataclasses.replace(m, reference=r, neighbours=dataclasses.replace(m.neighbours, reference=r))
    return m


@pytest.mark.parametrize("kind", ["square", "hexagonal", "honeycomb"])
@pytest.mark.parametrize("jitter", [0.0, 1e-3])
def test_run_vectors_bound_every_rows_bond_vectors(kind, jitter):
    """`run_vectors`: each run's vectors are its first rows' x0_k - x0_j,
    and every row's bond vector lies within the run's spread of them: a
    few ulps on the lattice, between the jitter's size and four times it
    where the reference positions are jittered."""
    m = _tall(kind, Fracture(1.5), jitter)
    st = kernels.stepper(m, np.zeros(m.neighbours.nnz, bool), np.full(m.neighbours.nnz, -1, np.int32)).__self__
    indptr = np.asarray(m.neighbours.indptr, np.int64)
    ref = m.reference
    assert np.diff(st.seg)[st.spat >= 0].max() > fracture_kernels._CHUNK
    for s_, p in enumerate(st.spat):
        if p < 0:
            assert st.sdev[s_] == 0.0
            continue
        P, j0, j1 = st.sper[s_], st.seg[s_], st.seg[s_ + 1]
        d = indptr[j0 + 1] - indptr[j0]
        ev = st.rvec[2 * p:2 * p + 2 * P * d].reshape(2, P, d)
        rows = np.arange(j0, j1)
        ks = m.neighbours.indices[indptr[rows][:, None] + np.arange(d)]
        vec = ref[ks] - ref[rows][:, None, :]  # (rows, d, 2)
        ph = (rows - j0) % P
        assert np.array_equal(vec[:P, :, 0], ev[0]) and np.array_equal(vec[:P, :, 1], ev[1])
        dev = max(np.abs(vec[:, :, 0] - ev[0][ph]).max(), np.abs(vec[:, :, 1] - ev[1][ph]).max())
        assert dev == st.sdev[s_]
    # a jittered bond vector moves by up to 2 jitter a coordinate, so from the first row's by up to 4
    assert st.sdev.max() < (1e-12 if jitter == 0.0 else 4 * jitter)
    if jitter:
        assert st.sdev.max() > jitter


@pytest.mark.parametrize("kind", ["square", "hexagonal", "honeycomb"])
@pytest.mark.parametrize("rule", [Rule("barycentre"), Rule("poisson", K=0.3), Rule("distance_weighted")],
                         ids=["barycentre", "poisson", "distance_weighted"])
@pytest.mark.parametrize("jitter", [0.0, 0.02])
def test_a_chunk_with_a_broken_or_breaking_bond_redoes_only_its_sub_chunk(kind, rule, jitter, monkeypatch):
    """Long runs with a few bonds broken beforehand and a few breaking now
    (random displacements past a threshold), on the lattice and on jittered
    reference positions, then the body stretched to the threshold along a bond:
    the run and CSR steppers give the same positions and break the same
    bonds, bit for bit, serial and parallel; and the
    rows taken on the exact path (`exact_rows`) are the CSR rows and at
    most a sub-chunk per row near such a bond, not their chunks."""
    m = _tall(kind, Fracture(1.6), jitter)
    m = dataclasses.replace(m, case=dataclasses.replace(m.case, rule=rule))
    nbh = m.neighbours
    rng = np.random.default_rng(11)
    broken = np.zeros(nbh.nnz, bool)
    pre = rng.choice(np.flatnonzero(nbh.partner >= 0), 6, replace=False)
    broken[pre] = True
    broken[nbh.partner[pre]] = True
    u = np.zeros((2, m.n_sites))
    # a few random sites far out: their bonds pass the threshold now
    far = rng.choice(m.n_body, 8, replace=False)
    u[:, far] = rng.normal(scale=0.9, size=(2, 8))
    u += rng.normal(scale=0.01, size=u.shape)
    lead = np.zeros(m.n_body, np.uint8)
    for parallel in (False, True):
        monkeypatch.setattr(kernels, "PARALLEL_MIN_SITES", 0 if parallel else 10**12)
        s1, s2, b1, b2 = _steppers(m, broken)
        st = s1.__self__
        o1, o2 = np.full_like(u, np.nan), np.full_like(u, np.nan)
        n1 = s1(u, o1, lead, 1)
        n2 = s2(u, o2, lead, 1)
        assert n1 == n2 > 0
        assert np.array_equal(b1, b2) and np.array_equal(o1, o2)
        assert np.array_equal(st.break_step, s2.__self__.break_step)
        csr_rows = int(np.diff(st.seg)[st.spat < 0].sum())
        assert s2.__self__.exact_rows[0] == m.n_body
        # the rows that can fail a sub-chunk: those holding a broken bond, the far sites and their
        # neighbours (bonds near the threshold); each fails at most its own sub-chunk
        rows = np.repeat(np.arange(m.n_body), np.diff(np.asarray(nbh.indptr, np.int64)))
        hot = np.union1d(rows[b1], far)
        hot = np.union1d(hot, rows[np.isin(nbh.indices, far)])
        assert csr_rows <= st.exact_rows[0] <= csr_rows + len(hot) * fracture_kernels._SUB_CHUNK
        assert st.exact_rows[0] < 0.2 * m.n_body
        # stretched along a bond direction to the threshold: the bonds along it sit on it, within the
        # jitter's spread (which the run's bond test must allow for); about half of them break
        s1, s2, b1, b2 = _steppers(m, broken)
        e = nbh.vector[0] / np.hypot(*nbh.vector[0])
        v = 0.6 * np.outer(e, m.reference @ e) + rng.normal(scale=1e-3, size=u.shape)
        o1, o2 = np.full_like(u, np.nan), np.full_like(u, np.nan)
        n1 = s1(v, o1, lead, 2)
        assert n1 == s2(v, o2, lead, 2) > 0.05 * m.n_body
        assert np.array_equal(b1, b2) and np.array_equal(o1, o2)
