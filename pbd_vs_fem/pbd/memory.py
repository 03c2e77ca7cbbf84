"""How much memory a PBD run takes: a formula a memory guard can call
before building anything.

The figures are bytes per site and per bond (directed neighbour-list
entry, ``nnz``) of the numpy arrays, measured with tracemalloc on the
square, hexagonal and honeycomb lattices (benchmarks/bench_pbd.py prints
the measured and the estimated peak side by side; tests/pbd/test_memory.py
holds them within a factor):

- the model (`build_model`): reference, lattice coordinates, kinds,
  leader regions, Poisson da (~87 B/site) and the neighbour list: indices,
  rows, shell, reference vector and length, reverse bond, pair id
  (~49 B/bond);
- its build peaks above that, at ~156 B/site + ~77 B/bond in all (the
  lattice coordinates of every bond's target, the frame search);
- a run adds its state (displacements, work buffers, broken flags:
  ~80 B/site + 1 B/bond) and 32 B/site per saved step (positions, PE1,
  PE2), held twice while the trajectory is stacked at the end.
"""

from __future__ import annotations

#: Bytes of the built model per site and per bond.
MODEL_SITE, MODEL_BOND = 87, 49
#: Peak of `build_model` per site and per bond (model included).
BUILD_SITE, BUILD_BOND = 156, 77
#: A run's own arrays per site and per bond, beside the model.
RUN_SITE, RUN_BOND = 80, 1
#: Per saved step and site: positions (16), PE1 (8), PE2 (8), twice while stacking.
SAVED_SITE = 2 * 32


def estimate_run_bytes(n_sites: int, n_saved_steps: int, nnz: int) -> int:
    """Peak bytes of ``run(build_model(case))`` with `n_saved_steps`
    saved steps (step 0 and the last included), `nnz` neighbour-list
    entries (about coordination x n_sites; twice that with a second shell).

    ``max(build peak, model + run state + saved steps)``, the per-site and
    per-bond constants of this module. Pass ``n_saved_steps = 0`` for the
    build and the stepping alone.
    """
    for name, v in (("n_sites", n_sites), ("n_saved_steps", n_saved_steps), ("nnz", nnz)):
        if isinstance(v, bool) or not isinstance(v, int) or v < 0:
            raise ValueError(f"{name} must be an integer >= 0, got {v!r}")
    build = BUILD_SITE * n_sites + BUILD_BOND * nnz
    run = (MODEL_SITE + RUN_SITE + SAVED_SITE * n_saved_steps) * n_sites + (MODEL_BOND + RUN_BOND) * nnz
    return int(max(build, run))
