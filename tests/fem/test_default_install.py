"""The FEM side of the main job without the ``[fast]`` extra (pypardiso
and numba hidden) gives the numbers of the install with it, to the
solvers' tolerance: the same mesh (read from one cache), SuperLU where
PARDISO was."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

_SCRIPT = """
import json, sys
if sys.argv[1] == "plain":
    sys.modules["pypardiso"] = None
    sys.modules["numba"] = None
from pbd_vs_fem.catalogue import get_case
from pbd_vs_fem.fast.pardiso import pardiso_available
from pbd_vs_fem.fem import LinearCaseSolver

case = get_case("astm_square")
d = case.leader_displacements(case.steps)
out = {"pardiso": pardiso_available()}
for nu in (0.3, -0.2):
    solver = LinearCaseSolver(case.with_fem(nu=nu))
    s = solver.solve(d)
    out[repr(nu)] = {"u": s.u.tolist(), "energy": s.strain_energy, "method": solver.method,
                     "reactions": {k: v.tolist() for k, v in s.reactions.items()}}
print(json.dumps(out))
"""


def _run(variant: str, cache) -> dict:
    env = {**os.environ, "PBD_VS_FEM_CACHE": str(cache)}
    r = subprocess.run([sys.executable, "-c", _SCRIPT, variant], capture_output=True, text=True, env=env, timeout=600)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout)


def test_main_job_fem_without_the_fast_extra_gives_the_same_numbers(tmp_path):
    fast = _run("fast", tmp_path)
    plain = _run("plain", tmp_path)
    assert plain["pardiso"] is False
    if not fast["pardiso"]:
        pytest.skip("pypardiso is not installed here: both runs took the plain path")
    for nu in ("0.3", "-0.2"):
        a, b = fast[nu], plain[nu]
        assert (a["method"], b["method"]) == ("pardiso", "direct")
        ua, ub = np.array(a["u"]), np.array(b["u"])
        np.testing.assert_allclose(ub, ua, rtol=0, atol=1e-9 * np.abs(ua).max())
        assert b["energy"] == pytest.approx(a["energy"], rel=1e-9)
        ra, rb = (np.array(list(x["reactions"].values())) for x in (a, b))
        np.testing.assert_allclose(rb, ra, rtol=0, atol=1e-9 * np.abs(ra).max())  # y sums cancel to 1e-6 of x
