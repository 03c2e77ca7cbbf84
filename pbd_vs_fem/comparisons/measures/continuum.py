"""The continuum limit of a linear rule, solved on the case's shape.

From the stencil moments (`stencil.moments`) a linear rule whose zeroth
moment is at most a position-dependent coupling and whose first moment
vanishes (a centrosymmetric neighbourhood) has the continuum equilibrium,
per displacement component alpha,

    div(D_alpha grad u_alpha) + sum_beta m_alpha_beta(x) u_beta = 0,

with D_alpha the symmetric 2 x 2 second-moment tensor of the block
(alpha, alpha) (`stencil.Moments.D`, xy entry halved) and m the zeroth
moment: zero for the barycentre rules; for the Poisson rule m_yx = K da(y),
da = -(y - y_c)/h, because at the fixed point the coupling reads the
barycentre's x output, which equals u_x. (The coupling's own second moment
multiplies the x equation's residual and drops out.)

Free edges: a frame site copies the displacement of its nearest body site,
so u(frame) - u(nearest) ~ (x_f - x_j) . grad u = 0 with x_f - x_j along
the edge normal: zero normal derivative per component, not the co-normal
condition n . D grad u = 0 of the operator. Where D has an off-diagonal
part in the edge frame (D_nt != 0) the weak form keeps the boundary term:

    int grad v . D grad u - int m u v - int_edges D_nt (t . grad u) v = 0.

Leaders are Dirichlet data on the components their region prescribes.
P2 on a body-fitted mesh of the shape (scalar per component, coupled
through m).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
import skfem
from scipy.spatial import Voronoi

from ...fem.interpolate import PointLocator, scalar_matrix
from ...fem.mesh import mesh_shape
from ...geometry import Box, Polygon
from ...pbd import lattice as lat, rules
from ...pbd.model import FOLLOWER
from . import stencil as st
from .metrics import rms_distance


@dataclass(frozen=True)
class ContinuumOperator:
    """D (2, 2, 2): the second-moment tensor of each component's equation;
    m0 (2, 2) and m1 (2, 2, 2): the zeroth moment as m0 + m1 . x (linear in
    the reference position, exact for the Poisson rule's da)."""

    D: np.ndarray
    m0: np.ndarray
    m1: np.ndarray


def continuum_operator(model) -> ContinuumOperator:
    """The continuum operator of `model`'s rule, read at its interior sites.

    Raises ValueError where the rule has no second-order continuum limit
    of this form (a first-order term: an asymmetric neighbourhood; a
    cross-component second-order term that is not the Poisson coupling's).
    """
    m = st.moments(model)
    inner = st.interior_sites(model)
    if not len(inner):
        raise ValueError(f"case {model.case.name!r} has no interior site to read its rule's stencil; accepted: a larger body")
    a = float(model.case.lattice.a)
    nD = float(np.sqrt((m.D[inner] ** 2).sum(axis=(1, 2, 3))).max())
    if np.abs(m.M1[inner]).max() > 1e-9 * nD / a:
        raise ValueError(
            f"case {model.case.name!r}: the rule's stencil has a first-order term (neighbourhood k = {model.case.k} "
            "is not centrosymmetric), so its continuum limit is not a second-order problem; accepted: a symmetric "
            "neighbourhood"
        )
    ref = np.asarray(model.reference, dtype=float)[inner]
    j = inner[np.argmin(np.hypot(*(ref - ref.mean(axis=0)).T))]
    Dc = m.D[j]
    for al in (0, 1):
        if np.abs(m.D[inner, al, al] - Dc[al, al]).max() > 1e-9 * nD:
            raise ValueError(f"case {model.case.name!r}: the rule's second-order part changes across the body")
    D = np.empty((2, 2, 2))
    for al in (0, 1):
        cxx, cyy, cxy = Dc[al, al]
        D[al] = [[cxx, cxy / 2], [cxy / 2, cyy]]
    # zeroth moment, fitted linear in position (exact for the rules here)
    X = np.column_stack([np.ones(len(inner)), ref])
    coef, *_ = np.linalg.lstsq(X, m.M0[inner].reshape(len(inner), 4), rcond=None)
    if np.abs(X @ coef - m.M0[inner].reshape(len(inner), 4)).max() > 1e-9:
        raise ValueError(f"case {model.case.name!r}: the rule's zeroth-order term is not linear in position")
    m0 = coef[0].reshape(2, 2)
    m1 = coef[1:].T.reshape(2, 2, 2)
    return ContinuumOperator(D, m0, m1)


@dataclass(frozen=True, eq=False)
class ContinuumSolution:
    """P2 field of the continuum limit: `u` (2, n_dofs) per component on
    `basis`; `at(points)` evaluates it."""

    basis: skfem.CellBasis
    u: np.ndarray
    locator: object
    deviation: float

    def at(self, points) -> np.ndarray:
        p = np.ascontiguousarray(points, dtype=float)
        size = float(np.ptp(self.basis.mesh.p, axis=1).max())
        S = scalar_matrix(self.basis, self.locator, p, "raise", self.deviation + 1e-9 * size)
        return np.column_stack([S @ self.u[0], S @ self.u[1]])


def _dirichlet(case, doflocs, disp):
    """(2, n) mask and values of the prescribed scalar DOFs per component."""
    n = doflocs.shape[1]
    owner = np.full(n, -1)
    for k, r in enumerate(case.leaders):
        owner[(owner < 0) & r.region.contains(doflocs.T)] = k
    fixed = np.zeros((2, n), dtype=bool)
    vals = np.zeros((2, n))
    for k, r in enumerate(case.leaders):
        for c, on in enumerate(r.components):
            if on:
                fixed[c, owner == k] = True
                vals[c, owner == k] = disp[k, c]
    return fixed, vals


def solve(case, op: ContinuumOperator, leader_displacements=None, h: float | None = None,
          mesh=None, source=None, dirichlet=None, conormal: bool = False) -> ContinuumSolution:
    """Solve the continuum limit `op` on `case`'s shape (P2, mesh size h,
    default the case's FEM h) with the leaders as Dirichlet data.

    For manufactured solutions: `mesh` replaces the shape's mesh, `source`
    f(x) -> (2, ...) is added to the equations (div(D grad u) + m u + f = 0),
    and `dirichlet` = (where, value) replaces the leaders: where(x) (2, n)
    -> mask (n,), value(x) -> (2, n). `conormal` drops the tangential edge
    term (the natural condition n . D grad u = 0 instead of the frame's).
    """
    deviation = 0.0
    if mesh is None:
        h = case.fem.h if h is None else h
        sm = mesh_shape(case.shape, h, {r.name: r.region for r in case.leaders})
        mesh, deviation = sm.mesh, sm.deviation
    basis = skfem.Basis(mesh, skfem.ElementTriP2())
    fb = skfem.FacetBasis(mesh, skfem.ElementTriP2())
    n = basis.N
    blocks = [[None, None], [None, None]]
    for al in (0, 1):
        Dm = op.D[al]

        @skfem.BilinearForm
        def stiff(u, v, w, Dm=Dm):
            g, q = u.grad, v.grad
            return (Dm[0, 0] * g[0] * q[0] + Dm[0, 1] * (g[1] * q[0] + g[0] * q[1]) + Dm[1, 1] * g[1] * q[1])

        @skfem.BilinearForm
        def edge(u, v, w, Dm=Dm):
            nx, ny = w.n[0], w.n[1]
            tx, ty = -ny, nx
            dnt = nx * (Dm[0, 0] * tx + Dm[0, 1] * ty) + ny * (Dm[1, 0] * tx + Dm[1, 1] * ty)
            return dnt * (tx * u.grad[0] + ty * u.grad[1]) * v

        A = skfem.asm(stiff, basis)
        if not conormal and abs(Dm[0, 1]) > 1e-14 * np.abs(Dm).max():
            A = A - skfem.asm(edge, fb)
        blocks[al][al] = A
    for al in (0, 1):
        for be in (0, 1):
            c0, c1 = op.m0[al, be], op.m1[al, be]
            if abs(c0) + np.abs(c1).sum() == 0:
                continue

            @skfem.BilinearForm
            def mass(u, v, w, c0=c0, c1=c1):
                return (c0 + c1[0] * w.x[0] + c1[1] * w.x[1]) * u * v

            M = skfem.asm(mass, basis)
            blocks[al][be] = (-M) if blocks[al][be] is None else blocks[al][be] - M
    for al in (0, 1):
        for be in (0, 1):
            if blocks[al][be] is None:
                blocks[al][be] = sp.csr_matrix((n, n))
    K = sp.bmat(blocks, format="csr")
    if dirichlet is None:
        disp = case.leader_displacements(case.steps) if leader_displacements is None else np.asarray(leader_displacements, float)
        fixed, vals = _dirichlet(case, basis.doflocs, disp)
    else:
        where, value = dirichlet
        m = np.asarray(where(basis.doflocs), dtype=bool)
        fixed, vals = np.stack([m, m]), np.asarray(value(basis.doflocs), dtype=float)
    fx = fixed.ravel()
    if not fx.any():
        raise ValueError(f"case {getattr(case, 'name', '?')!r}: no leader region holds a continuum DOF")
    u = np.where(fx, vals.ravel(), 0.0)
    free = np.flatnonzero(~fx)
    fix = np.flatnonzero(fx)
    rhs = -(K[free][:, fix] @ u[fix])
    if source is not None:
        f = np.concatenate([skfem.asm(skfem.LinearForm(lambda v, w, c=c: source(w.x)[c] * v), basis) for c in (0, 1)])
        rhs = rhs + f[free]
    u[free] = spla.spsolve(K[free][:, free].tocsc(), rhs)
    return ContinuumSolution(basis, u.reshape(2, n), PointLocator(mesh), deviation)


#: Where the continuum limit's free edges lie: "shape", the case's shape; "cells", the union of the
#: body sites' lattice (Voronoi) cells -- the line half a spacing beyond the edge rows, where the
#: frame's copy u_f = u_j is the centred difference of d_n u = 0 (`cells_domain`).
DOMAINS = ("shape", "cells")
#: The domain `error_split` (the comparison's and the calibration's lattice error) solves on: the
#: case's shape, which does not move with the spacing, so that the model-form part is the a -> 0
#: limit of the residual (the same at every spacing) and the lattice's domain offset (its cells
#: reach half a spacing beyond the edge rows, its fillets are a staircase) is lattice error. The
#: "cells" domain answers another question: whether the lattice converges to its own domain's
#: continuum at second order, the offset being the only first-order term (tests/comparisons).
DOMAIN = "shape"


@dataclass(frozen=True)
class CellUnion(Polygon):
    """The union of lattice cells as a polygon (`cells_domain`). It is
    simple by construction, so the pairwise self-crossing check of
    `Polygon` (quadratic in the vertex count) is not repeated."""

    def __post_init__(self):
        v = np.asarray(self.vertices, dtype=float)
        area = 0.5 * np.sum(v[:, 0] * np.roll(v[:, 1], -1) - np.roll(v[:, 0], -1) * v[:, 1])
        if area < 0:
            v = v[::-1]
        object.__setattr__(self, "vertices", tuple((float(a), float(b)) for a, b in v))


def _cell_polygons(g) -> list[np.ndarray]:
    """The Voronoi cell (m, 2), anticlockwise, of each basis site of the
    infinite lattice, relative to the site."""
    r = 4.0 * max(np.hypot(*g.a1), np.hypot(*g.a2))
    sites = lat.window(g, (-r, -r, r, r))
    vor = Voronoi(lat.positions(g, sites))
    out = []
    for b in range(len(g.basis)):
        i = int(np.flatnonzero((sites[:, 0] == 0) & (sites[:, 1] == 0) & (sites[:, 2] == b))[0])
        v = vor.vertices[vor.regions[vor.point_region[i]]] - lat.positions(g, sites[i:i + 1])[0]
        out.append(v[np.argsort(np.arctan2(v[:, 1], v[:, 0]))])
    return out


def cells_domain(model) -> CellUnion:
    """The union of the body sites' lattice cells: the region each site
    stands for, bounded half a spacing beyond the edge rows (along each
    bond that leaves the body). Interior cell edges cancel in pairs; the
    rest chain into the boundary. Refuses a union with holes or pinch
    points (a boundary that is not one loop)."""
    cells = _cell_polygons(model.geometry)
    n = model.n_body
    ref = np.asarray(model.reference, dtype=float)[:n]
    basis = np.asarray(model.sites)[:n, 2]
    starts, ends = [], []
    for b, c in enumerate(cells):
        p = ref[basis == b]
        starts.append((p[:, None, :] + c[None, :, :]).reshape(-1, 2))
        ends.append((p[:, None, :] + np.roll(c, -1, axis=0)[None, :, :]).reshape(-1, 2))
    S, E = np.concatenate(starts), np.concatenate(ends)
    q = 1e-7 * float(model.geometry.spacing)
    allp = np.concatenate([S, E])
    keys, first, inv = np.unique(np.round(allp / q).astype(np.int64), axis=0, return_index=True, return_inverse=True)
    pts = allp[first]  # each vertex at one of its own (unrounded) positions
    inv = inv.ravel()
    s, e = inv[: len(S)], inv[len(S):]
    # an edge shared by two cells appears once each way: it is interior
    key = np.minimum(s, e) * len(pts) + np.maximum(s, e)
    _, idx, cnt = np.unique(key, return_index=True, return_counts=True)
    keep = idx[cnt == 1]
    s, e = s[keep], e[keep]
    if len(np.unique(s)) != len(s):
        raise ValueError(f"case {model.case.name!r}: the body's cells touch at a corner (a pinch point); accepted: "
                         "a body whose cells form one region without holes")
    nxt = np.full(len(pts), -1)
    nxt[s] = e
    loop = [int(s[0])]
    while True:
        v = int(nxt[loop[-1]])
        if v == loop[0]:
            break
        loop.append(v)
    if len(loop) != len(s):
        raise ValueError(f"case {model.case.name!r}: the body's cells have {len(s) - len(loop)} edges off the outer "
                         "boundary (a hole or a separate part); accepted: a body whose cells form one region without holes")
    V = pts[loop]
    # drop vertices in the middle of a straight run
    a, c = np.roll(V, 1, axis=0), np.roll(V, -1, axis=0)
    cross = (V[:, 0] - a[:, 0]) * (c[:, 1] - V[:, 1]) - (V[:, 1] - a[:, 1]) * (c[:, 0] - V[:, 0])
    V = V[np.abs(cross) > 1e-9 * float(model.geometry.spacing) ** 2]
    return CellUnion(tuple(map(tuple, V)))


def domain_case(model, clamp: str = "box", domain: str = "shape"):
    """The case the continuum limit is solved on: the leaders' Dirichlet
    data ending where `clamp` says (`clamp_case`), on the shape `domain`
    says (`DOMAINS`)."""
    if domain not in DOMAINS:
        raise ValueError(f"unknown continuum domain {domain!r}; accepted: {', '.join(DOMAINS)}")
    case = clamp_case(model, clamp)
    return case if domain == "shape" else dataclasses.replace(case, shape=cells_domain(model))


def continuum_limit(model, h: float | None = None, clamp: str = "box", domain: str = DOMAIN) -> ContinuumSolution:
    """The continuum limit of `model`'s rule on its case's shape (or the
    lattice's own, `domain`), the leaders' Dirichlet data ending where
    `clamp` says (`clamp_case`)."""
    return solve(domain_case(model, clamp, domain), continuum_operator(model), h=h)


def lattice_error(model, positions, h: float | None = None, clamp: str = "box", domain: str = DOMAIN) -> float:
    """RMS over the followers of |u_PBD - u_continuum| over the largest
    leader displacement: how far the lattice is from its own continuum."""
    sol = continuum_limit(model, h=h, clamp=clamp, domain=domain)
    kind = np.asarray(model.kind)
    ref = np.asarray(model.reference, dtype=float)
    fol = kind == FOLLOWER
    u = np.asarray(positions, dtype=float)[fol] - ref[fol]
    return rms_distance(u, sol.at(ref[fol]), model.case.max_leader_displacement())


#: Clamp-line conventions: where a leader region's Dirichlet data ends.
CLAMPS = ("box", "sites", "half")
#: Where the FEM clamp line of a leader region lies by default in the
#: comparison and the calibration (docs/model.md, "Where the FEM clamp line lies").
CLAMP = "sites"


def clamp_case(model, clamp: str = "half"):
    """`model.case` with each leader box's finite sides moved to where its
    leader sites end: "sites" on the outermost leader sites, "half" half a
    lattice spacing beyond them (the line midway to the first followers);
    "box" keeps the boxes as written."""
    if clamp not in CLAMPS:
        raise ValueError(f"unknown clamp convention {clamp!r}; accepted: {', '.join(CLAMPS)}")
    case = model.case
    if clamp == "box":
        return case
    off = 0.5 * float(case.lattice.a) if clamp == "half" else 0.0
    ref = np.asarray(model.reference, dtype=float)[: model.n_body]
    reg = np.asarray(model.leader_region)[: model.n_body]
    out = []
    for k, r in enumerate(case.leaders):
        p = ref[reg == k]
        b = r.region
        side = dict(xmin=b.xmin, xmax=b.xmax, ymin=b.ymin, ymax=b.ymax)
        if len(p):
            if math.isfinite(b.xmax):
                side["xmax"] = float(p[:, 0].max()) + off
            if math.isfinite(b.xmin):
                side["xmin"] = float(p[:, 0].min()) - off
            if math.isfinite(b.ymax):
                side["ymax"] = float(p[:, 1].max()) + off
            if math.isfinite(b.ymin):
                side["ymin"] = float(p[:, 1].min()) - off
        out.append(dataclasses.replace(r, region=Box(**side)))
    return dataclasses.replace(case, leaders=tuple(out))


def error_split(model, sites, u_fem_fit, scale: float, h: float, clamp: str = "box") -> dict:
    """The comparison's error split in two, over the follower sites:
    ``error_rms_lattice`` (PBD equilibrium against the rule's continuum
    limit, on the case's shape with the same clamp line as the FEM by
    default: `DOMAIN`) and ``error_rms_model`` (that limit against
    elasticity at ν_fit: the a -> 0 limit of the residual); NaN with
    ``continuum_note`` saying why where the rule has no continuum limit of
    `continuum_operator`'s form."""
    case = model.case
    nan = float("nan")
    weights = rules.lookup(case.rule).weights
    if weights != "uniform" or case.fracture is not None:
        why = "fracture" if case.fracture is not None else f"the rule's votes are not uniform: {weights!r} weights"
        return {"error_rms_lattice": nan, "error_rms_model": nan,
                "continuum_note": f"no linear continuum limit of the votes' form ({why})"}
    try:
        sol = continuum_limit(model, h=h, clamp=clamp)
    except ValueError as e:
        return {"error_rms_lattice": nan, "error_rms_model": nan, "continuum_note": " ".join(str(e).split())}
    uc = sol.at(sites.points)
    return {"error_rms_lattice": rms_distance(sites.u, uc, scale), "error_rms_model": rms_distance(uc, u_fem_fit, scale)}
