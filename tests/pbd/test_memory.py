"""The memory formula against a run measured with tracemalloc."""

import math
import tracemalloc

import numpy as np
import pytest

from pbd_vs_fem.case import Case, LeaderRegion, Lattice, Program, Rule
from pbd_vs_fem.geometry import Box, Rectangle
from pbd_vs_fem.pbd import build_model, run
from pbd_vs_fem.pbd import fast
from pbd_vs_fem.pbd.memory import estimate_run_bytes

from pbd_helpers import needs_numba


def _case(kind, side, rule=None):
    return Case(
        "mem", "memory", Rectangle(side, side), Lattice(kind), rule=rule or Rule(),
        leaders=(LeaderRegion("left", Box(xmax=0.5)), LeaderRegion("right", Box(xmin=side - 1.0), Program((0.1, 0), 100))),
        steps=20,
    )


@pytest.mark.parametrize("kind, saved", [("square", 2), ("hexagonal", 6), ("honeycomb", 11)])
def test_estimate_is_an_upper_bound_of_the_measured_peak(kind, saved):
    # the uniform rules step on scipy whatever the backend: the kernels' bytes
    # are measured on the distance-weighted rule's
    rules = {"scipy": Rule(), "numba": Rule("distance_weighted")}
    peaks = {}
    for backend in ("scipy", "numba"):
        # compile / load what the run uses outside the measure
        run(build_model(_case(kind, 8.0, rules[backend])), steps=2, backend=backend)
        tracemalloc.start()
        try:
            m = build_model(_case(kind, 100.0, rules[backend]))
            run(m, steps=20, every=20 // (saved - 1) if saved > 2 else None, progress=False, backend=backend)
            _, peaks[backend] = tracemalloc.get_traced_memory()
        finally:
            tracemalloc.stop()
    # an upper bound of each path's peak, and not a loose one
    for backend, peak in peaks.items():
        on_kernels = backend == "numba" and fast.available()
        est = estimate_run_bytes(m.n_sites, saved, m.neighbours.nnz, kernels=on_kernels, distance=backend == "numba")
        assert peak <= est < 1.35 * peak, (backend, est, peak)
    # 'auto' at this size: the scipy path's
    assert estimate_run_bytes(m.n_sites, saved, m.neighbours.nnz) == estimate_run_bytes(
        m.n_sites, saved, m.neighbours.nnz, kernels=False)


@pytest.mark.parametrize("backend", ["scipy", "numba"])
def test_fracture_estimate_is_an_upper_bound_of_a_breaking_run(backend):
    """A run whose bonds break holds break steps, pair ids and bond vectors
    beside: the estimate with fracture=True stays above its peak."""
    import dataclasses

    from pbd_vs_fem.case import Fracture

    case = dataclasses.replace(_case("hexagonal", 60.0), fracture=Fracture(1.02))
    run(build_model(dataclasses.replace(_case("hexagonal", 8.0), fracture=Fracture(1.02))), steps=2, backend=backend)
    tracemalloc.start()
    try:
        m = build_model(case)
        tr = run(m, steps=20, progress=False, backend=backend)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert tr.broken[-1] > 0
    est = estimate_run_bytes(m.n_sites, 2, m.neighbours.nnz, kernels=backend == "numba" and fast.available(),
                             fracture=True)
    assert peak <= est < 2.0 * peak, (est, peak)
    assert estimate_run_bytes(m.n_sites, 2, m.neighbours.nnz, fracture=False) < est


@needs_numba
@pytest.mark.parametrize("kind", ["square", "honeycomb"])
def test_distance_weighted_estimate_is_an_upper_bound_on_the_kernels(kind):
    """The fused distance-weighted step (its run kernels of period 1 read
    the reference positions in place, flat; those of period 2, the
    honeycomb's, a (2, N) copy) stays under the estimate (every step saved,
    so that the run, not the build, makes the peak), and the estimate
    counts the copy."""
    import dataclasses

    from pbd_vs_fem.case import Rule

    case = dataclasses.replace(_case(kind, 100.0), rule=Rule("distance_weighted"))
    run(build_model(dataclasses.replace(_case(kind, 8.0), rule=Rule("distance_weighted"))), steps=2, backend="numba")
    tracemalloc.start()
    try:
        m = build_model(case)
        tr = run(m, steps=20, every=1, progress=False, backend="numba")
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    est = estimate_run_bytes(m.n_sites, len(tr.steps), m.neighbours.nnz, kernels=True, distance=True)
    assert peak <= est < 1.35 * peak, (est, peak)
    assert est == estimate_run_bytes(m.n_sites, len(tr.steps), m.neighbours.nnz, kernels=True) + 16 * m.n_sites


def test_estimate_grows_with_every_argument_and_checks_them():
    for kernels in (False, True):
        base = estimate_run_bytes(10_000, 2, 40_000, kernels)
        assert estimate_run_bytes(20_000, 2, 40_000, kernels) > base
        assert estimate_run_bytes(10_000, 20, 40_000, kernels) > base
        assert estimate_run_bytes(10_000, 2, 80_000, kernels) > base
    # the fused kernels hold no CSR operator: less per bond
    assert estimate_run_bytes(10_000, 2, 40_000, True) < estimate_run_bytes(10_000, 2, 40_000, False)
    with pytest.raises(ValueError, match="n_sites"):
        estimate_run_bytes(-1, 2, 3)


def test_max_leader_displacement_is_the_maximum_over_every_step():
    """Computed at the programs' breakpoints only; the same as over all steps."""
    from pbd_vs_fem.catalogue import CASES

    table = Program(table=((3.5, 2.0, -1.0), (7.2, -4.0, 0.5), (11.0, 0.5, 0.5)))
    cases = list(CASES.values()) + [
        Case("t", "table", Rectangle(10.0, 4.0), Lattice("square"),
             leaders=(LeaderRegion("l", Box(xmax=0.5), table),), steps=s)
        for s in (0, 2, 5, 9, 30)
    ]
    for case in cases:
        u = case.leader_displacements(np.arange(case.steps + 1))
        brute = float(np.max(np.linalg.norm(u, axis=-1))) if u.size else 0.0
        assert case.max_leader_displacement() == brute, case.name


@pytest.mark.parametrize("name", ["shear_honeycomb", "astm_square_2g", "tensile_rect_centred_cn5_fracture"])
def test_block_build_of_the_neighbour_lists_is_the_same_model(name, monkeypatch):
    """The neighbour lists built a few rows at a time equal the one-block build."""
    from pbd_vs_fem.catalogue import CASES
    from pbd_vs_fem.pbd import model as model_mod

    whole = build_model(CASES[name])
    monkeypatch.setattr(model_mod, "_BUILD_BLOCK", 7)
    blocks = build_model(CASES[name])
    assert whole.n_body > 7 * 10
    for f in ("reference", "sites", "kind", "leader_region"):
        assert np.array_equal(getattr(whole, f), getattr(blocks, f)), f
    for f in ("indptr", "indices", "rows", "shell", "partner", "pair", "vector", "length"):
        assert np.array_equal(getattr(whole.neighbours, f), getattr(blocks.neighbours, f)), f
    assert (whole.frame_matrix != blocks.frame_matrix).nnz == 0
