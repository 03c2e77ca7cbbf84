"""The PBD engine's optional compiled paths (numba), fenced.

Every module under this package imports numba; nothing outside it does.
The plain path (numpy + scipy.sparse, in `pbd.engine`, `pbd.elastic`) is
the reference twin of each, and the tests compare the two.

`available` answers whether the compiled paths may be used: numba
imports and the environment variable `ENV` is not "0" (the one switch
that forces the plain path, read here only). The loaders below import a
compiled module on first use, so that a process that steps with scipy
never loads numba (about 0.2 s).

`auto_kernel_min_sites` is the one size policy of the engine's 'auto'
backend: from how many sites the fused step kernels pay for the numba
load and their first call (measured; see the constants).
"""

from __future__ import annotations

import importlib.util
import os
import sys

from ...rule_kinds import lookup

#: Environment variable: "0" forces the plain (scipy) path everywhere.
ENV = "PBD_VS_FEM_FAST"


def available() -> bool:
    """Whether the compiled paths may be used: numba is installed (and not
    hidden) and `ENV` is not "0"."""
    if os.environ.get(ENV, "").strip() == "0":
        return False
    if "numba" in sys.modules:
        return sys.modules["numba"] is not None
    try:
        return importlib.util.find_spec("numba") is not None
    except (ImportError, ValueError):
        return False


#: Below this many sites 'auto' steps with scipy. Loading numba and the
#: cached kernels costs a process about 0.4-0.6 s once, more than the paper's
#: specimens (10^2 to 10^4 sites, a few hundred to 2650 steps) spend stepping
#: with scipy. Measured at 20 732 sites, loads 5-9 on 2 cores (ms/step, the
#: serial kernels against scipy; benchmarks/bench_pbd.py ``--only small``):
#: distance-weighted 0.69 / 2.48, 0.79 / 3.18; fracture 0.89 / 1.86,
#: 1.46 / 3.30; barycentre 0.26 / 0.25, 0.41 / 0.32: a uniform rule (CSR
#: products need no weights) gains from `UNIFORM_KERNEL_MIN_SITES` on.
KERNEL_MIN_SITES = 20_000
#: 'auto' takes the kernels for the uniform rules (barycentre, Poisson)
#: without fracture from this many sites on: at 101 757 sites the serial
#: kernel and scipy were level (1.04 / 1.11, 0.60 / 0.64 ms), at 10^6 the
#: kernels ahead (14.9 / 31.7, 23.1 / 38.6 ms).
UNIFORM_KERNEL_MIN_SITES = 100_000


def auto_kernel_min_sites(case) -> int:
    """The size from which backend 'auto' steps `case` with the kernels."""
    uniform = case.fracture is None and lookup(case.rule).weights == "uniform"
    return UNIFORM_KERNEL_MIN_SITES if uniform else KERNEL_MIN_SITES


def load_kernels():
    """The fused step kernels (`fast.kernels`)."""
    from . import kernels as module  # lazy: numba, an optional dependency (~0.2 s to load)

    return module


def load_elastic_assembly():
    """The elastic rule's compiled assembly passes (`fast.elastic_assembly`)."""
    from . import elastic_assembly as module  # lazy: numba, an optional dependency (~0.2 s to load)

    return module


def load_multigrid():
    """The aggregation multigrid (`fast.multigrid`)."""
    from . import multigrid as module  # lazy: numba, an optional dependency (~0.2 s to load)

    return module
