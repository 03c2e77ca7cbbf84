"""Vectorised assembly of vector-valued (2D displacement) forms.

DOF numbering is scikit-fem's for ``ElementVector(E)``: vector DOF
``2 k + c`` is component c of scalar DOF k, and local vector DOF ``2 s + c``
is component c of local scalar basis function s. So one scalar basis gives
all the shape-function gradients and the vector basis only the numbering.

Quadrature-point arrays carry the element and point axes last:
``(..., n_elements, n_points)``.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
import scipy.sparse as sp
import skfem


@dataclass(frozen=True)
class Space:
    """A P1 or P2 vector space on a triangle mesh.

    scalar : the scalar CellBasis (P1 or P2) on the mesh and quadrature.
    dphi : (n_local, 2, n_elements, n_points) scalar basis gradients.
    dx : (n_elements, n_points) quadrature weights times |det J|.
    order : 1 or 2.
    vector : skfem CellBasis of ``ElementVector(ElementTriP{order})``,
        built on first use (it holds every vector basis function's values
        and gradients, about 300 bytes per DOF that the solvers never read:
        the numbering below comes from the scalar basis).
    """

    scalar: skfem.CellBasis
    dphi: np.ndarray
    dx: np.ndarray
    order: int

    @cached_property
    def vector(self) -> skfem.CellBasis:
        return skfem.Basis(self.mesh, skfem.ElementVector(self.scalar.elem), quadrature=self.scalar.quadrature)

    @property
    def mesh(self) -> skfem.MeshTri:
        return self.scalar.mesh

    @property
    def n_dofs(self) -> int:
        return 2 * self.scalar.N

    @cached_property
    def element_dofs(self) -> np.ndarray:
        """(2 n_local, n_elements) global vector DOFs, local order 2 s + c."""
        d = self.scalar.element_dofs
        out = np.empty((2 * d.shape[0], d.shape[1]), dtype=d.dtype)
        out[0::2] = 2 * d
        out[1::2] = 2 * d + 1
        return out

    @cached_property
    def doflocs(self) -> np.ndarray:
        """(n_dofs, 2) location of every vector DOF."""
        return np.repeat(self.scalar.doflocs.T, 2, axis=0)

    def gradient(self, u: np.ndarray) -> np.ndarray:
        """(2, 2, n_elements, n_points) displacement gradient du_c/dx_j of DOF vector u."""
        n = self.dphi.shape[0]
        ue = u[self.element_dofs].reshape(n, 2, -1)
        return np.einsum("sce,sjeq->cjeq", ue, self.dphi, optimize=True)


ELEMENTS = {1: skfem.ElementTriP1, 2: skfem.ElementTriP2}


def make_space(mesh: skfem.MeshTri, order: int, intorder: int | None = None) -> Space:
    """The P`order` vector space on `mesh`.

    The default quadrature integrates grad-grad forms exactly (1 point for
    P1, 3 for P2); pass `intorder` for nonlinear integrands.
    """
    if order not in ELEMENTS or isinstance(order, bool):
        raise ValueError(f"element order must be 1 or 2, got {order!r}")
    if intorder is None:
        intorder = 2 * (order - 1)
    elem = ELEMENTS[order]()
    if intorder <= 1:
        # the centroid, exact to degree 1 (scikit-fem's lowest rule on
        # triangles has 3 points: three times the gradients to store and sum
        # for fields that are constant on a P1 element)
        scalar = skfem.Basis(mesh, elem, quadrature=(np.full((2, 1), 1.0 / 3.0), np.array([0.5])))
    else:
        scalar = skfem.Basis(mesh, elem, intorder=intorder)
    dphi = np.stack([b[0].grad for b in scalar.basis])
    return Space(scalar=scalar, dphi=dphi, dx=scalar.dx, order=order)


class Assembler:
    """Sums element matrices and vectors into global CSR matrices and vectors.

    The interleaved numbering makes the vector matrix a 2 x 2 block matrix
    over the scalar DOFs, so the sparsity pattern is found once on the
    scalar element DOFs (n_local^2 entries per element, not 4 n_local^2),
    and each assembly is four `bincount`s into that pattern. Built once per
    space, it serves every Newton iteration.
    """

    def __init__(self, space: Space):
        d = space.scalar.element_dofs.astype(np.int64)  # (n, ne)
        N = space.scalar.N
        n = d.shape[0]
        keys = (d[:, None, :] * N + d[None, :, :]).ravel()  # (n, n, ne) row-major keys
        del d
        # np.unique(keys, return_inverse=True), holding fewer arrays of this
        # size at once (it was the assembly's peak memory)
        order = np.argsort(keys)
        sk = keys[order]
        del keys
        new = np.empty(len(sk), dtype=bool)
        new[:1] = True
        np.not_equal(sk[1:], sk[:-1], out=new[1:])
        ukeys = sk[new]
        del sk
        slot = np.cumsum(new, dtype=np.int64)
        slot -= 1
        del new
        self._inv = np.empty_like(slot)
        self._inv[order] = slot
        del order, slot
        rows = ukeys // N
        self._indices = (ukeys - rows * N).astype(np.int32)
        del ukeys
        self._indptr = np.concatenate([[0], np.cumsum(np.bincount(rows, minlength=N))]).astype(np.int32)
        del rows
        self._n, self._N = n, N
        self._dofs = space.element_dofs.ravel()

    def matrix(self, local: np.ndarray) -> sp.csr_matrix:
        """CSR (2N, 2N) from element matrices (2n, 2n, ne), local index 2 s + c.

        Every matrix from one assembler has the same sorted CSR pattern.
        """
        n = self._n
        L = local.reshape(n, 2, n, 2, -1)
        return self.matrix_from_blocks(lambda c, d: L[:, c, :, d, :])

    def matrix_from_blocks(self, block) -> sp.csr_matrix:
        """CSR (2N, 2N) whose (c, d) component block has element matrices
        ``block(c, d)`` of shape (n, n, ne): rows test component c, columns trial d.

        """
        N = self._N
        nnz = len(self._indices)
        data = np.empty((nnz, 2, 2))
        for c in range(2):
            for d in range(2):
                data[:, c, d] = np.bincount(self._inv, weights=np.ravel(block(c, d)), minlength=nnz)
        K = sp.bsr_matrix((data, self._indices, self._indptr), shape=(2 * N, 2 * N))
        del data
        return K.tocsr()

    def vector(self, local: np.ndarray) -> np.ndarray:
        """Global vector (2N,) from element vectors (2n, ne)."""
        return np.bincount(self._dofs, weights=local.ravel(), minlength=2 * self._N)


def tangent_local(space: Space, A: np.ndarray) -> np.ndarray:
    """Element matrices (m, m, ne) of ``int A_cjdl dv_c/dx_j du_d/dx_l``.

    A : (2, 2, 2, 2, ne, nq) tangent moduli dP_cj / dF_dl at the quadrature points.
    """
    n = space.dphi.shape[0]
    Adx = A * space.dx
    Ke = np.einsum("cjdleq,sjeq,tleq->sctde", Adx, space.dphi, space.dphi, optimize=True)
    return Ke.reshape(2 * n, 2 * n, -1)


def internal_local(space: Space, P: np.ndarray) -> np.ndarray:
    """Element vectors (m, ne) of ``int P_cj dv_c/dx_j``; P : (2, 2, ne, nq)."""
    n = space.dphi.shape[0]
    fe = np.einsum("cjeq,sjeq->sce", P * space.dx, space.dphi, optimize=True)
    return fe.reshape(2 * n, -1)


def body_force(space: Space, f) -> np.ndarray:
    """Load vector of a body force ``f(x) -> (2, ...)`` for x of shape (2, ...)."""
    # a rule of its own: the space's may be the one point its gradients need
    b = skfem.Basis(space.mesh, space.scalar.elem, intorder=2 * space.order + 1)
    x = b.mapping.F(b.X)  # (2, ne, nq)
    fx = np.asarray(f(x), dtype=float)
    n = space.dphi.shape[0]
    phi = np.stack([np.asarray(f_[0]) for f_ in b.basis])  # (n, ne, nq)
    fe = np.einsum("ceq,seq->sce", fx * b.dx, phi, optimize=True).reshape(2 * n, -1)
    return np.bincount(space.element_dofs.ravel(), weights=fe.ravel(), minlength=space.n_dofs)


def traction(space: Space, facets: np.ndarray, t, intorder: int | None = None) -> np.ndarray:
    """Load vector of a surface traction ``t(x) -> (2, ...)`` on boundary `facets`.

    `t` may also be a constant (2,) vector. Used by the verification tests
    (traction boundary conditions); the case solves are traction-free.
    """
    fb = skfem.FacetBasis(space.mesh, space.vector.elem, facets=np.asarray(facets),
                          intorder=intorder if intorder is not None else 2 * space.order + 2)

    @skfem.LinearForm
    def load(v, w):
        if callable(t):
            tv = np.asarray(t(w.x), dtype=float)
        else:
            tv = np.asarray(t, dtype=float).reshape(2, 1, 1) * np.ones_like(w.x)
        return tv[0] * v[0] + tv[1] * v[1]

    return skfem.asm(load, fb)
