"""What `pbd-vs-fem compare` imports before it computes: only what it uses.

Heavy optional modules load where they are used (numba by the fused
kernels from 20 000 sites, pandas and dask by the sweep's table and
cluster, gmsh by its mesher): a small comparison must not pay for them.
(meshio and pyamg, 0.03 s of CPU each after what the comparison loads
anyway, are imported with the modules that use them.)
"""

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
LAZY = ("pandas", "numba", "gmsh", "dask", "distributed")


def test_the_compare_path_imports_no_heavy_optional_module():
    code = ("import sys, pbd_vs_fem.cli, pbd_vs_fem.casefile, pbd_vs_fem.comparisons, pbd_vs_fem.fem, "
            "pbd_vs_fem.comparisons.outputs.plots; print(' '.join(m for m in %r if m in sys.modules))" % (LAZY,))
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True, env=env)
    assert out.stdout.strip() == ""


def test_a_comparison_computed_without_figures_imports_no_plotting_library():
    """The comparison itself (PBD, FEM, fields at the sites, ν fit, lag
    curve, energy, continuum split) loads no matplotlib: the figures are
    drawn by the painter's processes, which import it meanwhile
    (pbd_vs_fem/fast/painters.py)."""
    code = ("import sys; from pbd_vs_fem.catalogue import get_case; from pbd_vs_fem.comparisons.studies.compare import compare_case; "
            "from pbd_vs_fem.comparisons.outputs import figure_data; c = compare_case(get_case('astm_square')); "
            "[f(c) for _, f, _ in figure_data.FIGURES]; "
            "print(' '.join(m for m in ('matplotlib', 'PIL', 'fontTools') if m in sys.modules))")
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True, env=env)
    assert out.stdout.strip() == ""


def test_the_first_figures_are_sent_before_the_fit():
    """The comparison's work before its first figures are sent to the
    painter is the state at ν alone: the ν fit, and the figure of its
    curve, come after. (The fit's scipy.optimize is imported with its
    module: 0.05 s of CPU, no difference in `compare`'s wall time in a
    paired measurement.)"""
    code = ("from pbd_vs_fem.catalogue import get_case; from pbd_vs_fem.comparisons.studies import compare; "
            "seen = []; real = compare.fit_nu; compare.fit_nu = lambda *a, **k: (seen.append('fit'), real(*a, **k))[1]; "
            "compare.compare_case(get_case('astm_square'), ready=lambda s, n: seen.append(n[0])); print(seen)")
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True, env=env)
    assert out.stdout.strip() == str(["overlay.png", "lag_curve.png", "fit", "nu_fit_curve.png"])
