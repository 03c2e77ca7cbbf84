"""Small cases shared by the FEM tests (a module, not conftest, so that its
name cannot clash with other test folders' conftest)."""

import numpy as np
import skfem

from pbd_vs_fem.case import Case, FEMSettings, LeaderRegion, Program
from pbd_vs_fem.geometry import ASTMD638, Box, Rectangle


def astm_case(**fem) -> Case:
    """The catalogue's ASTM specimen: Type I at 30/19 units per mm, grips
    held, the right one pulled +x at 2.5 units/step for 150 steps."""
    s = ASTMD638("I", scale=30 / 19)
    gl, gr = s.grips()
    return Case(
        name="astm_test", description="ASTM D638 Type I, right grip pulled", shape=s, steps=150,
        leaders=(LeaderRegion("left", gl, Program()),
                 LeaderRegion("right", gr, Program(velocity=(2.5, 0.0), ramp_steps=150))),
        fem=FEMSettings(**fem),
    )


def rectangle_case(**fem) -> Case:
    """A 20 x 10 rectangle: a left column held, a box on the right edge
    (not the full height) sheared and pulled."""
    return Case(
        name="rect_test", description="rectangle with two leader boxes", shape=Rectangle(20.0, 10.0), steps=10,
        leaders=(LeaderRegion("left", Box(xmax=1.5), Program()),
                 LeaderRegion("right", Box(xmin=18.5, ymin=2.5, ymax=7.5), Program(velocity=(0.2, 0.1), ramp_steps=10))),
        fem=FEMSettings(**fem),
    )


def distorted_square(n: int, amplitude: float = 0.25, seed: int = 0, L: float = 1.0) -> skfem.MeshTri:
    """An n x n tensor mesh of [0, L]^2 with its interior vertices moved at random.

    Each interior vertex moves by up to `amplitude` * L / n in each direction
    (amplitude < 0.5 keeps every triangle valid): the patch tests' mesh.
    """
    m = skfem.MeshTri.init_tensor(np.linspace(0, L, n + 1), np.linspace(0, L, n + 1))
    rng = np.random.default_rng(seed)
    p = m.p.copy()
    interior = m.interior_nodes()
    p[:, interior] += amplitude * (L / n) * rng.uniform(-1, 1, size=(2, len(interior)))
    return skfem.MeshTri(p, m.t)
