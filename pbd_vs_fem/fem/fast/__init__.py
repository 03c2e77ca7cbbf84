"""Optional compiled paths of the FEM side (numba, the ``[fast]`` extra),
each beside its plain twin in `fem`, which the tests compare it with.

`compiled` is the one place that imports them, on first use: a process
that neither builds a new mesh nor assembles a large P1 system never
loads numba."""

from __future__ import annotations

import types


def compiled() -> types.SimpleNamespace | None:
    """The compiled modules, `p1_assembly` (the fused P1 assembly) and
    `star_search` (the mesher's star searches), imported together; None
    where numba is not installed. numba is what costs (0.14 s of CPU,
    0.4 s wall at load 7); the two modules add 0.01 s on top of it."""
    try:
        from . import p1_assembly, star_search  # lazy: numba, an optional dependency (0.14 s of CPU to load)
    except ImportError:
        return None
    return types.SimpleNamespace(p1_assembly=p1_assembly, star_search=star_search)
