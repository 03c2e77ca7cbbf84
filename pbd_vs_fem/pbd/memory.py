"""How much memory a PBD run takes: a formula a memory guard can call
before building anything.

The figures are bytes per site and per bond (directed neighbour-list
entry, ``nnz``) of the numpy arrays, measured with tracemalloc on the
square, hexagonal and honeycomb lattices at 1e4 and 1e5 sites
(benchmarks/bench_pbd.py prints the measured and the estimated peak side
by side; tests/pbd/test_memory.py holds the estimate above the measured
peak on both step paths):

- the model (`build_model`): reference (float64), lattice coordinates
  (int32), kinds and leader regions (int8), row pointers (~38 B/site) and
  the neighbour list: indices and reverse bonds (int32), shells (int8)
  (~9 B/bond); the index arrays body/frame/leader/follower (int32), the
  rows and the pair ids (4 B/bond each), the Poisson rule's da (8 B/site)
  and the reference bond vectors and lengths (24 B/bond) are computed on
  first use, which a fused-kernel run without fracture (and, for da,
  without the Poisson rule) never makes;
- its build peaks at ~67 B/site + ~10 B/bond in all, model included, plus
  the transients of one block of the neighbour-list match (`_BUILD_BLOCK`
  rows of a basis: ~19-34 B a bond of the block), plus about 1 MB
  whatever the size;
- a run adds its state (displacements and the step's output, broken
  flags: ~32 B/site + 1 B/bond on the fused kernels, where the break steps
  are held only where bonds can break; the scipy path its CSR operator,
  a copy without the leaders' rows (`Engine._follower_rows`, 12 B/bond),
  the rows and the bond vectors as well: ~52 B/site + 81 B/bond; the
  fused distance-weighted and fracture steps of a body with runs of period
  2, the honeycomb's, the reference positions by coordinate for those
  runs, 16 B/site more: counted for every lattice, an upper bound)
  and 32 B/site per saved step (positions, PE1, PE2), written in place into
  arrays grown as the run saves (not stacked at the end, which held them
  twice).
"""

from __future__ import annotations

import math
import os
import re

from .. import rule_kinds
from ..case import COORDINATION, Case
from . import fast
from .lattice import geometry
from .model import _BUILD_BLOCK as BUILD_BLOCK_ROWS

#: Bytes of the built model per site and per bond.
MODEL_SITE, MODEL_BOND = 40, 9
#: Peak of `build_model` per site and per bond (model included), and per
#: bond of one block of its neighbour-list match (`model._BUILD_BLOCK` rows).
BUILD_SITE, BUILD_BOND, BUILD_BLOCK_BOND = 70, 12, 34
#: Body rows per block of the neighbour-list build: `BUILD_BLOCK_ROWS`.
#: A run's own arrays per site and per bond, beside the model: on the fused
#: kernels, on the scipy path.
RUN_SITE, RUN_BOND = 34, 2
#: What the fused kernels of the rules that read the reference positions
#: (distance weights, fracture) hold beside, per site, where the body has
#: runs of period 2 (honeycomb): those positions by coordinate, (2, N), for
#: those runs (`fast.rows.run_helpers`).
RUN_REF_SITE = 16
SCIPY_RUN_SITE, SCIPY_RUN_BOND = 55, 82
#: What the distance weights hold beside on the scipy path, per bond (the
#: bond difference operator, the components and lengths of the bonds):
#: measured on square and hexagonal runs of 1e4 sites, 22-31 B/bond.
SCIPY_DISTANCE_BOND = 40
#: What a run with fracture holds beside, per bond (break steps, pair ids,
#: bond vectors and lengths, the frame operator's rebuilds, the broken
#: bonds' work arrays): measured on square, hexagonal and honeycomb runs at
#: 4e3 to 1e5 sites breaking 76-681 pairs, both step paths (up to ~95 B/bond).
FRACTURE_BOND = 100
#: Per saved step and site: positions (16), PE1 (8), PE2 (8), and the
#: capacity grown by a sixteenth ahead of need.
SAVED_SITE = 34
#: Bytes a build or a run holds whatever its size (index tables, caches).
FIXED = 1 << 20


def estimate_run_bytes(n_sites: int, n_saved_steps: int, nnz: int, kernels: bool | None = None,
                       fracture: bool = False, distance: bool = False) -> int:
    """Peak bytes of ``run(build_model(case))`` with `n_saved_steps`
    saved steps (step 0 and the last included), `nnz` neighbour-list
    entries (about coordination x n_sites; twice that with a second shell).

    ``FIXED + max(build peak, model + run state + saved steps)``, the
    build peak with the transients of one block of its neighbour-list
    match (bonds of `BUILD_BLOCK_ROWS` rows at most), the
    per-site and per-bond constants of this module; `kernels` whether the
    run steps with the fused kernels (None: where the engine's 'auto'
    backend takes them, numba present, distance weights or fracture, from
    `fast.KERNEL_MIN_SITES` sites; elsewhere the scipy path's larger
    figures); `fracture` whether bonds
    can break (`FRACTURE_BOND` more per bond); `distance` whether the rule
    weighs by distance (with `fracture`: `RUN_REF_SITE` more per site on
    the fused kernels). Pass
    ``n_saved_steps = 0`` for the build and the stepping alone.
    """
    for name, v in (("n_sites", n_sites), ("n_saved_steps", n_saved_steps), ("nnz", nnz)):
        if isinstance(v, bool) or not isinstance(v, int) or v < 0:
            raise ValueError(f"{name} must be an integer >= 0, got {v!r}")
    if kernels is None:
        kernels = fast.available() and (fracture or distance) and n_sites >= fast.KERNEL_MIN_SITES
    rs, rb = (RUN_SITE, RUN_BOND) if kernels else (SCIPY_RUN_SITE, SCIPY_RUN_BOND)
    block = nnz * min(1.0, BUILD_BLOCK_ROWS / max(n_sites, 1))
    build = BUILD_SITE * n_sites + BUILD_BOND * nnz + BUILD_BLOCK_BOND * block
    if fracture:
        rb += FRACTURE_BOND
    if kernels and (fracture or distance):
        rs += RUN_REF_SITE
    if distance and not kernels:
        rb += SCIPY_DISTANCE_BOND
    run = (MODEL_SITE + rs + SAVED_SITE * n_saved_steps) * n_sites + (MODEL_BOND + rb) * nnz
    return int(FIXED + max(build, run))


# ------------------------------------------------------------- the guard ---
# `check_run_memory` refuses a run whose estimate is above the limit: by
# default `DEFAULT_FRACTION` of the memory available now, overridden by
# ``max_bytes`` (the CLI's ``--max-memory``) or the environment variable `ENV`.
#: Default limit: this fraction of the memory available when the run starts.
DEFAULT_FRACTION = 0.5
#: Environment variable with a limit such as "8G" (overridden by max_bytes).
ENV = "PBD_VS_FEM_MAX_MEMORY"


def _cell_area(case: Case) -> tuple[float, int]:
    g = geometry(case.lattice)
    return abs(float(g.a1[0] * g.a2[1] - g.a1[1] * g.a2[0])), len(g.basis)


def estimate_sites(case: Case) -> int:
    """Lattice sites the model considers: those of the shape's bounding box
    grown by the frame's two shells (an upper bound of body plus frame)."""
    x0, y0, x1, y1 = case.shape.bounds
    area, nb = _cell_area(case)
    pad = 4.0 * max(float(case.lattice.a), float(case.lattice.b or case.lattice.a))
    return int(math.ceil((x1 - x0 + pad) * (y1 - y0 + pad) / area * nb))


def saved_steps(case: Case, steps: int | None, every: int | None) -> int:
    """How many steps a run keeps: step 0, every `every`-th, the figure's, the last."""
    steps = case.steps if steps is None else int(steps)
    n = 2 + len(case.saved_steps)
    if every is not None:
        n += steps // max(int(every), 1)
    return n


def estimate_case_bytes(case: Case, steps: int | None = None, every: int | None = None,
                        n_saved: int | None = None) -> int:
    """Peak bytes of a run of `case` (`estimate_run_bytes` on the sites of
    `estimate_sites`, their bonds and the saved steps), before building it."""
    n = estimate_sites(case)
    k = case.neighbours.k or COORDINATION[case.lattice.kind]
    if case.neighbours.second_shell:
        k = 3 * k  # the second shell holds about twice the first (square: 4 + 8)
    s = saved_steps(case, steps, every) if n_saved is None else int(n_saved)
    return estimate_run_bytes(int(n), int(s), int(n * k), fracture=case.fracture is not None,
                              distance=rule_kinds.lookup(case.rule).reads_configuration)


def available_bytes() -> int:
    """Memory available now (MemAvailable), or the physical memory."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    try:
        return int(os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):  # pragma: no cover
        return 1 << 34


_UNITS = {"": 1, "k": 1 << 10, "m": 1 << 20, "g": 1 << 30, "t": 1 << 40}


def parse_bytes(text: str) -> int:
    """'512M', '8G', '1.5g', '100000' -> bytes."""
    m = re.fullmatch(r"\s*([0-9]*\.?[0-9]+(?:e[0-9]+)?)\s*([kmgt]?)i?b?\s*", str(text), re.IGNORECASE)
    if not m or float(m.group(1)) <= 0:
        raise ValueError(f"a memory size must be a positive number with an optional unit K, M, G or T, got {text!r}")
    return int(float(m.group(1)) * _UNITS[m.group(2).lower()])


def format_bytes(n: float) -> str:
    for unit, f in (("TB", 1 << 40), ("GB", 1 << 30), ("MB", 1 << 20), ("kB", 1 << 10)):
        if n >= f:
            return f"{n / f:.3g} {unit}"
    return f"{int(n)} B"


def memory_limit(max_bytes: int | None = None) -> tuple[int, str]:
    """The limit in bytes and where it comes from."""
    if max_bytes is not None:
        return int(max_bytes), "--max-memory"
    env = os.environ.get(ENV)
    if env:
        try:
            return parse_bytes(env), ENV
        except ValueError as e:
            raise ValueError(f"{ENV}: {e}") from None
    return int(DEFAULT_FRACTION * available_bytes()), f"{DEFAULT_FRACTION:g} of the memory available"


def check_run_memory(case: Case, steps: int | None = None, every: int | None = None,
                     max_bytes: int | None = None, n_saved: int | None = None) -> int:
    """Refuse (ValueError) a run whose estimate is above the limit; return the estimate."""
    need = estimate_case_bytes(case, steps, every, n_saved)
    limit, source = memory_limit(max_bytes)
    if need > limit:
        n = estimate_sites(case)
        s = saved_steps(case, steps, every) if n_saved is None else n_saved
        raise ValueError(
            f"case {case.name!r}: about {n:.3g} sites x {s} saved steps need about {format_bytes(need)}, "
            f"above the limit of {format_bytes(limit)} ({source}); accepted: a coarser lattice, a smaller shape, "
            f"a larger --every, or a higher --max-memory (or {ENV})"
        )
    return need
