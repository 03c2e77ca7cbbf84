"""The PBD engine's optional compiled paths (numba), fenced.

Every module under this package imports numba; nothing outside it does.
The plain path (numpy + scipy.sparse, in `pbd.engine`, `pbd.elastic`) is
the reference twin of each, and the tests compare the two.

`available` answers whether the compiled paths may be used: numba
imports and the environment variable `ENV` is not "0" (the one switch
that forces the plain path, read here only). The loaders below import a
compiled module on first use, so that a process that steps with scipy
never loads numba (about 0.2 s); `compiled` is the one place that
imports them.

`auto_kernel_min_sites` is the one size policy of the engine's 'auto'
backend: from how many sites the fused step kernels pay for the numba
load and their first call (measured; see the constants).
"""

from __future__ import annotations

import importlib.util
import os
import sys
import types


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
#: with scipy. The kernels (distance weights, fracture) measured against
#: scipy, paired, ms/step medians of the scipy / kernel ratio (astm_square
#: refined, loads 2.5-8.5 on 2 shared cores): 7 285 sites distance-weighted
#: 1.79, fracture 1.51; 107 829 sites 2.57, 1.94; 950 953 sites 2.54, 3.88.
KERNEL_MIN_SITES = 20_000


def auto_kernel_min_sites(case) -> int:
    """The size from which backend 'auto' steps `case` with the kernels
    (where they cover it: `fast.kernels.covers`)."""
    return KERNEL_MIN_SITES


def compiled() -> types.SimpleNamespace:
    """The compiled modules, `kernels`, `elastic_assembly`, `multigrid` and
    `neohookean_step`, imported together on first use: numba is what costs
    (0.14 s of CPU, 0.4 s wall at load 7); the modules add 0.04 s on top of it."""
    from . import elastic_assembly, kernels, multigrid, neohookean_step  # lazy: numba, an optional dependency (0.14 s of CPU to load)

    return types.SimpleNamespace(kernels=kernels, elastic_assembly=elastic_assembly, multigrid=multigrid,
                                 neohookean_step=neohookean_step)


def load_kernels():
    """The fused step kernels (`fast.kernels`)."""
    return compiled().kernels


def load_elastic_assembly():
    """The elastic rule's compiled assembly passes (`fast.elastic_assembly`)."""
    return compiled().elastic_assembly


def load_multigrid():
    """The aggregation multigrid (`fast.multigrid`)."""
    return compiled().multigrid
