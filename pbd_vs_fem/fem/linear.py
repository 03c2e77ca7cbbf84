"""Linear 2D isotropic elasticity.

``K = lam K_lam + mu K_mu`` with ``K_lam = int div u div v`` and
``K_mu = int 2 eps(u):eps(v)``: both parts are assembled once per mesh, so a
new Poisson ratio costs a sparse sum, not a re-assembly.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from .assembly import Assembler, Space


@dataclass(frozen=True)
class StiffnessParts:
    """K_lam and K_mu (CSR, n_dofs x n_dofs) of one space."""

    K_lam: sp.csr_matrix
    K_mu: sp.csr_matrix

    def combine(self, lam: float, mu: float) -> sp.csr_matrix:
        """The stiffness matrix of the material (lam, mu)."""
        a, b = self.K_lam, self.K_mu
        if a.indices is b.indices or (a.nnz == b.nnz and np.array_equal(a.indptr, b.indptr)
                                      and np.array_equal(a.indices, b.indices)):
            return sp.csr_matrix((lam * a.data + mu * b.data, a.indices, a.indptr), shape=a.shape)
        return (lam * a + mu * b).tocsr()


def stiffness_parts(space: Space) -> StiffnessParts:
    """Assemble K_lam and K_mu (the element integrals are exact)."""
    # G(j, l)[s, t, e] = int dphi_s/dx_j dphi_t/dx_l over element e, one (j, l) at a time
    # (the whole (2, 2, n, n, ne) array was the assembly's peak memory)
    dphi, dx = space.dphi, space.dx

    def G(j, l):
        return np.einsum("seq,teq,eq->ste", dphi[:, j], dphi[:, l], dx, optimize=True)

    trace = G(0, 0) + G(1, 1)
    asm = Assembler(space)
    # block (c, d): test component c, trial component d.
    # div u div v -> dphi_s/dx_c dphi_t/dx_d;
    # 2 eps(u):eps(v) = grad u : grad v + grad u : grad v^T -> delta_cd trace + dphi_s/dx_d dphi_t/dx_c
    K_lam = asm.matrix_from_blocks(lambda c, d: G(c, d))
    K_mu = asm.matrix_from_blocks(lambda c, d: G(d, c) + trace if c == d else G(d, c))
    # one assembler, one sparsity pattern for both: a material costs one vector operation
    return StiffnessParts(K_lam, K_mu)


def stiffness(space: Space, lam: float, mu: float) -> sp.csr_matrix:
    """The stiffness matrix of one material, assembled directly: the same
    matrix as ``stiffness_parts(space).combine(lam, mu)`` without holding
    both parts (a single solve at 1e6 DOFs needs one matrix less at its peak)."""
    dphi, dx = space.dphi, space.dx

    def G(j, l):
        return np.einsum("seq,teq,eq->ste", dphi[:, j], dphi[:, l], dx, optimize=True)

    asm = Assembler(space)
    # one element array at a time beside the one being summed (each is
    # 8 n^2 bytes per element): G(1, 0) is G(0, 1) with s and t swapped
    trace = G(0, 0)
    trace += G(1, 1)
    trace *= mu

    def block(c, d):
        if c == d:
            b = G(c, c)
            b *= lam + mu
            b += trace
            return b
        g = G(0, 1)
        b = lam * (g if c == 0 else g.transpose(1, 0, 2))
        b += mu * (g.transpose(1, 0, 2) if c == 0 else g)
        return b

    return asm.matrix_from_blocks(block)


def strain(space: Space, u: np.ndarray) -> np.ndarray:
    """Small strain (2, 2, ne, nq) of DOF vector u."""
    g = space.gradient(u)
    return 0.5 * (g + g.transpose(1, 0, 2, 3))


def stress(eps: np.ndarray, lam: float, mu: float) -> np.ndarray:
    """In-plane stress ``lam tr(eps) I + 2 mu eps`` (2, 2, ...)."""
    tr = eps[0, 0] + eps[1, 1]
    return lam * tr * np.eye(2).reshape(2, 2, *([1] * (eps.ndim - 2))) + 2 * mu * eps


def energy_density(eps: np.ndarray, lam: float, mu: float) -> np.ndarray:
    """Strain energy density ``lam/2 tr(eps)^2 + mu eps:eps``."""
    tr = eps[0, 0] + eps[1, 1]
    return 0.5 * lam * tr * tr + mu * np.einsum("ij...,ij...->...", eps, eps)
