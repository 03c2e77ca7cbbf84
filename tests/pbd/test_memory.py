"""The memory formula against a run measured with tracemalloc."""

import math
import tracemalloc

import numpy as np
import pytest

from pbd_vs_fem.case import Case, LeaderRegion, Lattice, Program
from pbd_vs_fem.geometry import Box, Rectangle
from pbd_vs_fem.pbd import build_model, run
from pbd_vs_fem.pbd.memory import estimate_run_bytes


def _case(kind, side):
    return Case(
        "mem", "memory", Rectangle(side, side), Lattice(kind),
        leaders=(LeaderRegion("left", Box(xmax=0.5)), LeaderRegion("right", Box(xmin=side - 1.0), Program((0.1, 0), 100))),
        steps=20,
    )


@pytest.mark.parametrize("kind, saved", [("square", 2), ("hexagonal", 6), ("honeycomb", 11)])
def test_estimate_within_a_factor_of_the_measured_peak(kind, saved):
    case = _case(kind, 100.0)
    run(build_model(_case(kind, 8.0)), steps=2)  # compile / load the kernels outside the measure
    tracemalloc.start()
    try:
        m = build_model(case)
        run(m, steps=20, every=20 // (saved - 1) if saved > 2 else None, progress=False)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    est = estimate_run_bytes(m.n_sites, saved, m.neighbours.nnz)
    assert 1 / 1.5 < est / peak < 1.5, (est, peak)


def test_estimate_grows_with_every_argument_and_checks_them():
    base = estimate_run_bytes(10_000, 2, 40_000)
    assert estimate_run_bytes(20_000, 2, 40_000) > base
    assert estimate_run_bytes(10_000, 20, 40_000) > base
    assert estimate_run_bytes(10_000, 2, 80_000) > base
    with pytest.raises(ValueError, match="n_sites"):
        estimate_run_bytes(-1, 2, 3)
