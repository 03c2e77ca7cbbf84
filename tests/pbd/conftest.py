"""tests/pbd on the default install: ``PBD_VS_FEM_HIDE_NUMBA=1`` hides numba
from the engine (as a `pip install .` without the `[fast]` extra has none),
so that the whole directory runs on the plain path; the tests of the
compiled paths themselves are then skipped (`pbd_helpers.needs_numba`)."""

import os
import sys

if os.environ.get("PBD_VS_FEM_HIDE_NUMBA") == "1":
    sys.modules["numba"] = None
