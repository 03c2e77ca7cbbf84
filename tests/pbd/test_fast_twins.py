"""The compiled paths (pbd/fast/, numba) against their plain twins (scipy,
numpy, pyamg): the same trajectories and relaxed states to rounding or to
the solvers' tolerance, the plain path wherever numba is absent or
switched off (PBD_VS_FEM_FAST=0), and a package that works without numba."""

import dataclasses
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from pbd_vs_fem.case import Fracture, Lattice, Rule
from pbd_vs_fem.catalogue import get_case
from pbd_vs_fem.pbd import Engine, build_model, equilibrium, fast, run
from pbd_vs_fem.pbd import elastic as el

from pbd_helpers import needs_numba, tensile

ROOT = Path(__file__).resolve().parents[2]


def test_the_switch_and_a_hidden_numba_turn_the_compiled_paths_off(monkeypatch):
    monkeypatch.setenv(fast.ENV, "0")
    assert not fast.available()
    monkeypatch.delenv(fast.ENV)
    monkeypatch.setitem(sys.modules, "numba", None)
    assert not fast.available()


def test_without_the_compiled_paths_every_backend_steps_with_scipy(monkeypatch):
    monkeypatch.setenv(fast.ENV, "0")
    m = build_model(tensile(rule=Rule("distance_weighted"), steps=4))
    assert Engine(m, backend="numba").kernel is None
    a = run(m, backend="numba", progress=False)
    b = run(m, backend="scipy", progress=False)
    assert np.array_equal(a.positions, b.positions)


@needs_numba
@pytest.mark.parametrize("rule, fracture", [(Rule("distance_weighted"), None), (Rule(), Fracture(1.05)),
                                            (Rule("poisson", K=0.2), Fracture(1.05))],
                         ids=["distance_weighted", "fracture", "poisson_fracture"])
def test_the_fused_step_is_the_step_with_the_switch_off_to_rounding(rule, fracture, monkeypatch):
    """The cases the kernels step (the uniform rules without fracture step on
    scipy either way): the numba backend, then the same with the switch off."""
    m = build_model(tensile(lattice=Lattice("hexagonal"), rule=rule, fracture=fracture, steps=40))
    assert Engine(m, backend="numba").kernel is not None
    a = run(m, backend="numba", every=1, progress=False)
    monkeypatch.setenv(fast.ENV, "0")
    assert Engine(m, backend="numba").kernel is None
    b = run(m, backend="numba", every=1, progress=False)
    assert np.abs(a.positions - b.positions).max() <= 1e-12
    assert np.array_equal(a.broken, b.broken)
    if fracture is not None:
        assert a.broken[-1] > 0  # the fracture path was exercised


@needs_numba
@pytest.mark.parametrize("name", ["astm_square", "astm_square_poisson"])
def test_the_multigrid_and_pyamg_give_the_same_relaxed_state(name, monkeypatch):
    m = build_model(get_case(name))
    scale = m.case.max_leader_displacement()
    x_lu = equilibrium(m, method="lu")
    x_fast = equilibrium(m, method="amg")
    monkeypatch.setenv(fast.ENV, "0")
    x_plain = equilibrium(m, method="amg")
    assert np.abs(x_fast - x_lu).max() <= 1e-9 * scale
    assert np.abs(x_plain - x_lu).max() <= 1e-9 * scale


@needs_numba
def test_the_compiled_elastic_assembly_is_the_numpy_one():
    case = tensile(lattice=Lattice("hexagonal"), rule=Rule("elastic"), w=20.0, h=8.0)
    m = build_model(case)
    a = el.stiffness(m, 0.3, "stress", compiled=False)
    b = el.stiffness(m, 0.3, "stress", compiled=True)
    assert np.abs((a.matrix() - b.matrix())).max() <= 1e-12 * np.abs(a.matrix()).max()


def test_the_package_runs_and_relaxes_without_numba(tmp_path):
    """A process in which numba cannot be imported (the default install)
    steps, relaxes and writes a run; the numbers are this process's."""
    code = (
        "import sys; sys.modules['numba'] = None\n"
        "import numpy as np\n"
        "from pbd_vs_fem.catalogue import get_case\n"
        "from pbd_vs_fem.case import Rule\n"
        "import dataclasses\n"
        "from pbd_vs_fem.pbd import build_model, equilibrium, run, write_run\n"
        "m = build_model(dataclasses.replace(get_case('astm_square'), rule=Rule('distance_weighted')))\n"
        "t = run(m, steps=30, every=10, backend='numba', progress=False)\n"
        "e = equilibrium(build_model(get_case('astm_square')), method='amg')\n"
        f"write_run(m, t, {str(tmp_path / 'out')!r}, figures=False, vtu=False)\n"
        f"np.savez({str(tmp_path / 'plain.npz')!r}, x=t.positions, e=e)\n"
        "print('numba' in sys.modules and sys.modules['numba'] is not None)\n"
    )
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True, env=env)
    assert out.stdout.strip() == "False"
    assert (tmp_path / "out" / "pbd.npz").exists()
    plain = np.load(tmp_path / "plain.npz")
    m = build_model(dataclasses.replace(get_case("astm_square"), rule=Rule("distance_weighted")))
    t = run(m, steps=30, every=10, backend="scipy", progress=False)
    assert np.abs(plain["x"] - t.positions).max() <= 1e-12
    x_lu = equilibrium(build_model(get_case("astm_square")), method="lu")
    assert np.abs(plain["e"] - x_lu).max() <= 1e-9 * get_case("astm_square").max_leader_displacement()
