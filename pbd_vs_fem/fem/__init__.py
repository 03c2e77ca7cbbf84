"""Finite-element elasticity (scikit-fem) on the shapes and leader motions of a case.

Linear and compressible neo-Hookean 2D elasticity, P1 or P2, plane stress
or plane strain, on a body-fitted Triangle mesh whose lines follow the leader
regions. Knows nothing of the PBD engine.
"""

from .problem import FEMSolution, LinearCaseSolver, solve_case
from .neohookean import LoadError
from .output import cli_run

__all__ = ["FEMSolution", "LinearCaseSolver", "solve_case", "cli_run", "LoadError"]
