"""`fem.star_search` compiled by numba (the ``[fast]`` extra).

Not a copy: each function is compiled from the plain module's own code,
with the calls between them bound to their compiled versions, so the two
cannot drift apart; the plain module is the reference twin the tests
compare this with. Compiles in about 2 s on first use, cached on disk after.
"""

from __future__ import annotations

import types

from numba import njit

from .. import star_search as _plain

#: The functions compiled, with numba's options: the small helpers of the
#: searches' inner loops are inlined into their callers.
_OPTIONS = {
    "_star": {}, "_tri_quality": {"inline": "always"}, "_too_big": {"inline": "always"},
    "_star_quality": {}, "_star_centre": {"inline": "always"}, "_maxmin_sweeps": {},
    "_star_sine_ratio": {}, "_ratio_sweeps": {},
}

# the plain module's globals (numpy, math, the directions), its functions
# replaced by their compiled versions as each is made
_scope = dict(vars(_plain))
for _name, _options in _OPTIONS.items():
    _f = getattr(_plain, _name)
    _scope[_name] = njit(cache=True, **_options)(types.FunctionType(_f.__code__, _scope, _name, _f.__defaults__))

_maxmin_sweeps = _scope["_maxmin_sweeps"]
_ratio_sweeps = _scope["_ratio_sweeps"]
