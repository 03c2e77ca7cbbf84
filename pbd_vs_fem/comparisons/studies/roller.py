"""Roller grips and rigid rotations of the calibration: ν under roller-grip
tension at several angles and spacings, why a roller column is empty, and
the strain a rigid rotation of four corner leaders leaves (see
`calibration`)."""

from __future__ import annotations

import dataclasses
import math
from typing import Optional

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy.sparse.csgraph import breadth_first_order

from ...case import Case, FEMSettings, LeaderRegion, Program
from ...geometry import Box, Rectangle
from ...pbd import elastic_neohookean, rules
from ...pbd.engine import fixed_point_system, prescribed
from ...pbd.model import FOLLOWER
from ..measures import engines
from ..measures.fields import follower_field
from ..measures.metrics import nu_gauge
from ..measures.stencil import stacked_operator
from .sweep import BAND, LATTICE_PARAMS, STRAIN, Config, Specimen

#: Roller-grip tension directions, degrees from the lattice's first primitive vector: 0 and 90 pull along
#: x and y of the lattice as built; 30 and 45 pull along x of the lattice turned by -30 and -45 degrees
#: (`Lattice.rotation`), on the same specimen.
ROLLER_ANGLES = (0, 30, 45, 90)
#: Rigid rotations of the leaders (four corner sites turned about the specimen's centre): the
#: linearised small one (the strain is linear in its angle, reported per radian) and a finite one.
ROTATION_SMALL, ROTATION_FINITE = 1e-3, math.radians(30.0)
#: An equilibrium is accepted where one Jacobi step moves no follower by more than this fraction of the
#: largest displacement (the leaders' or the state's).
EQUILIBRIUM_TOL = 1e-8


def roller_case(config: Config, specimen: Specimen, axis: int = 0, a: Optional[float] = None,
                K: Optional[float] = None, scale: float = 1.0, angle: float = 0.0,
                K_scaling: str = "none", column: bool = False) -> Case:
    """Tension between roller grips along x (axis 0) or y (1): the bands
    prescribe only the pulled component, one corner row of the held band
    is clamped (it fixes the free translation). `angle` (degrees) turns the
    lattice by -angle, so that the pull is at +angle to its first vector.
    `K_scaling` is the rule's (`Rule.K_scaling`: "a2" scales K with a²).

    `column`: each end is the single column of body sites within
    `COLUMN` a of the body's extreme along the pull (and the pinned corner
    that column's lowest site), not a band `BAND` deep. A band of two or
    more columns holds them at one displacement: a strain-free block whose
    lateral contraction is not the gauge's, so that even a material reads
    a ν_roller below its ν there (`column_ends`)."""
    W, H = specimen.width * scale, specimen.height * scale
    lat = LATTICE_PARAMS[config.lattice]
    if a is not None:
        lat = dataclasses.replace(lat, a=a, b=None if lat.b is None else lat.b * a / lat.a)
    if angle:
        lat = dataclasses.replace(lat, rotation=-float(angle))
    pin = 0.45 * lat.a
    if axis == 0:
        held, moved, corner, d, c = Box(xmax=BAND), Box(xmin=W - BAND), Box(xmax=BAND, ymax=pin), (STRAIN * W, 0.0), "x"
    else:
        held, moved, corner, d, c = Box(ymax=BAND), Box(ymin=H - BAND), Box(ymax=BAND, xmax=pin), (0.0, STRAIN * H), "y"
    case = Case(
        name=f"calibration_roller_{config.lattice}_{config.neighbourhood}_{config.label}_{axis}",
        description=f"Roller-grip tension on {W:g} x {H:g}.", shape=Rectangle(W, H), lattice=lat,
        neighbours=config.neighbours, rule=config.rule_of(K, K_scaling),
        leaders=(LeaderRegion("corner", corner), LeaderRegion("held", held, constrain=c),
                 LeaderRegion("moved", moved, Program(velocity=d, ramp_steps=1), constrain=c)),
        steps=1, gauge=Box(0.25 * W, 0.75 * W, 0.25 * H, 0.75 * H),
    )
    return column_ends(case, axis) if column else case


#: The single-column roller ends (`roller_case(column=True)`): the sites within this fraction of the
#: spacing of the body's extreme along the pull (less than half a spacing: one column on every lattice
#: whose end column is straight).
COLUMN = 0.45


def column_ends(case: Case, axis: int) -> Case:
    """`case` (a `roller_case`) with its held and moved regions cut to the
    single column of body sites at each end along `axis` and its corner to
    the held column's least site across it."""
    model = engines.pbd().build_model(case)
    ref = np.asarray(model.reference, dtype=float)[: model.n_body]
    t = COLUMN * float(case.lattice.a)
    lo, hi = float(ref[:, axis].min()), float(ref[:, axis].max())
    ends = (ref[:, axis] <= lo + t, ref[:, axis] >= hi - t)
    if min(int(e.sum()) for e in ends) < 2:
        raise ValueError(f"no end column: {min(int(e.sum()) for e in ends)} body site within {COLUMN:g} a of an end "
                         f"along the pull (the {case.lattice.kind} lattice's end is a staircase there)")
    low = float(ref[ends[0], 1 - axis].min())
    ax, cr = "xy"[axis], "xy"[1 - axis]
    held = Box(**{f"{ax}max": lo + t})
    moved = Box(**{f"{ax}min": hi - t})
    corner = Box(**{f"{ax}max": lo + t, f"{cr}max": low + t})
    corner_r, held_r, moved_r = case.leaders
    return dataclasses.replace(case, leaders=(dataclasses.replace(corner_r, region=corner),
                                              dataclasses.replace(held_r, region=held),
                                              dataclasses.replace(moved_r, region=moved)))


def prescribed_components(model) -> np.ndarray:
    """(n_body, 2) bool: the displacement components the leaders prescribe
    at the case's last step (both for a clamped region, one for a roller)."""
    fixed = np.zeros((model.n_body, 2), dtype=bool)
    lid = np.flatnonzero(model.leaders_at(model.case.steps))
    fixed[lid] = prescribed(model.case)[model.leader_region[lid]]
    return fixed


def unreached(model) -> np.ndarray:
    """(n_body, 2) bool: the displacement components (of sites not
    prescribed in them) from which the rule's votes reach no prescribed
    site. Their set is closed under the row-stochastic votes, so the
    fixed-point system is singular there: with no source they stay at rest
    under the Jacobi steps; with one (the Poisson coupling) they drift."""
    W, _ = fixed_point_system(model)
    nb = model.n_body
    fixed = prescribed_components(model)
    # edges k -> j where j votes with k; a super-source (index nb) feeds the prescribed sites
    G = W.T.tocoo()
    out = np.zeros((nb, 2), dtype=bool)
    for c in (0, 1):
        src = np.flatnonzero(fixed[:, c])
        rows = np.concatenate([G.row, np.full(len(src), nb)])
        cols = np.concatenate([G.col, src])
        A = sp.csr_matrix((np.ones(len(rows)), (rows, cols)), shape=(nb + 1, nb + 1))
        reached = np.zeros(nb + 1, dtype=bool)
        reached[breadth_first_order(A, nb, directed=True, return_predecessors=False)] = True
        out[:, c] = ~reached[:nb] & ~fixed[:, c]
    return out


def equilibrium_structure(model) -> tuple[np.ndarray, Optional[str]]:
    """The `unreached` components of `model` and why there is no
    equilibrium (None where there is one), decided from the votes' graph
    alone, before any solve, so the same under every solver and thread
    count: a part of the body reaches no leader in either component (the
    fixed-point system is singular there), or unreached components that a
    source drives (a constant term, or the Poisson coupling, which feeds
    u_y from u_x: the Jacobi steps drift without bound)."""
    if rules.lookup(model.case.rule).weights == "stiffness":
        # no votes to follow: the fixed point is the stiffness system, regular where the leaders hold its
        # rigid motions (the direct solve and `solved_equilibrium`'s one-step check decide)
        return np.zeros((model.n_body, 2), dtype=bool), None
    gone = unreached(model)
    k = model.case.k
    adrift = gone.all(axis=1) & ~prescribed_components(model).any(axis=1)
    if adrift.any():
        return gone, (f"singular: {int(adrift.sum())} sites are connected to no leader in either component "
                      f"(k = {k}), so the fixed-point system is singular there")
    if not gone.any():
        return gone, None
    n = model.n_body
    _, c = stacked_operator(model)
    source = np.abs(np.where(gone, np.stack([c[:n], c[n:]], axis=1), 0.0)).max() > 0
    if source or (rules.lookup(model.case.rule).lateral and gone[:, 1].any()):
        comp = "xy"[int(np.flatnonzero(gone.any(axis=0))[0])]
        return gone, (f"no equilibrium: u_{comp} of {int(gone.sum())} sites reaches no prescribed site "
                      f"(k = {k}), so the fixed-point system is singular, and a source drives them: "
                      "the Jacobi steps drift without bound")
    return gone, None


def _body_operator(model) -> tuple[sp.csr_matrix, np.ndarray]:
    """The rule on stacked body displacements [u_x; u_y] (2 n_body), the
    frame following its assigned body sites: ``A_body``, ``c``."""
    A, c = stacked_operator(model)
    n = model.n_body
    follow = sp.vstack([sp.identity(n, format="csr"), model.frame_matrix]) if model.n_frame else sp.identity(n)
    P = sp.block_diag([follow, follow], format="csr")  # (2 N, 2 n)
    return (A @ P).tocsr(), c


def _equilibrium_at_rest(model, disp, gone) -> np.ndarray:
    """Positions (N, 2) of the fixed point where the `unreached` components
    `gone` (which no source drives) stay at rest, their limit from rest
    under the Jacobi steps: the prescribed components take the leaders'
    displacements, the others solve the fixed-point system (a sparse LU:
    every one of them reaches a prescribed site, so it is regular)."""
    n = model.n_body
    fixed = prescribed_components(model)
    u = np.zeros((n, 2))
    u[fixed] = disp[model.leader_region[:n]][fixed]
    A, c = _body_operator(model)
    known = np.concatenate([fixed[:, 0] | gone[:, 0], fixed[:, 1] | gone[:, 1]])
    free, held = np.flatnonzero(~known), np.flatnonzero(known)
    us = np.concatenate([u[:, 0], u[:, 1]])
    if len(free):
        S = (sp.identity(len(free), format="csc") - A[free][:, free]).tocsc()
        us[free] = spla.splu(S).solve(A[free][:, held] @ us[held] + c[free])
    ub = np.stack([us[:n], us[n:]], axis=1)
    full = np.zeros((model.n_sites, 2))
    full[:n] = ub
    if model.n_frame:
        full[n:] = model.frame_matrix @ ub
    return np.asarray(model.reference, dtype=float) + full


def one_step(model, u: np.ndarray) -> np.ndarray:
    """The body sites' displacements (n_body, 2) after one step of the rule
    from displacements `u` (N, 2) held at the leaders: the linear rules'
    affine step, or the finite-strain elastic rule's own (nonlinear) step."""
    n = model.n_body
    energy = rules.elastic_model(model.case.rule)
    if energy is not None and energy.finite_strain:
        uT = np.ascontiguousarray(u.T)
        out = uT.copy()
        elastic_neohookean.Stepper(model)(uT, out, model.case.steps)
        return out[:, :n].T
    A, c = stacked_operator(model)
    new = A @ np.concatenate([u[:, 0], u[:, 1]]) + c
    return np.stack([new[:n], new[n:]], axis=1)


def solved_equilibrium(model, leader_displacements=None, method: str = "auto") -> tuple[Optional[np.ndarray], str]:
    """The PBD equilibrium of a linear rule and "ok", or None and why there
    is none (`equilibrium_structure`: decided before any solve), or the
    solve returns a state that one Jacobi step moves. Where `unreached`
    components have no source the state is the Jacobi steps' limit from
    rest (they stay at 0, the rest solved directly) and the reason says so
    after "ok: ". `method` is the engine's (`pbd.equilibrium`) for a body
    whose every component reaches a prescribed site."""
    if not engines.has_exact_equilibrium(model.case):
        return None, "no exact equilibrium (the rule's weights depend on the configuration)"
    gone, why = equilibrium_structure(model)
    if why is not None:
        return None, why
    ref = np.asarray(model.reference, dtype=float)
    disp = (np.asarray(model.case.leader_displacements(model.case.steps)) if leader_displacements is None
            else np.asarray(leader_displacements, dtype=float))
    scale = float(np.abs(disp).max()) or 1.0
    with np.errstate(all="ignore"):
        if gone.any():
            x = _equilibrium_at_rest(model, disp, gone)
        else:
            x = np.asarray(engines.pbd().equilibrium(model, disp, method=method), dtype=float)
    note = "ok"
    if gone.any():
        comp = "xy"[int(np.flatnonzero(gone.any(axis=0))[0])]
        note = (f"ok: u_{comp} of {int(gone.sum())} sites reaches no prescribed site (k = {model.case.k}) and has no "
                "source; it stays at rest under the Jacobi steps (the steps' limit, not a unique equilibrium)")
    u = x - ref
    if not np.all(np.isfinite(u)):
        return None, "no equilibrium: the direct solve is not finite"
    n = model.n_body
    new = one_step(model, u)
    fol = np.flatnonzero(np.asarray(model.kind)[:n] == FOLLOWER)
    r = float(np.abs(new[fol] - u[fol]).max(initial=0.0))
    if not r <= EQUILIBRIUM_TOL * max(scale, float(np.abs(u).max())):
        return None, (f"no equilibrium: one Jacobi step from the direct solve moves a follower by {r / scale:.1e} "
                      f"of the pull (k = {model.case.k}: an ill-conditioned or singular system)")
    return x, note


def roller_result(config: Config, specimen: Specimen, **kw) -> tuple[float, str]:
    """(ν_gauge, "ok") of the PBD equilibrium under roller-grip tension,
    (ν_gauge, "ok: ...") with a note where part of it is the Jacobi steps'
    limit from rest (`solved_equilibrium`), or (NaN, why there is none)."""
    try:
        case = roller_case(config, specimen, **kw)
    except ValueError as e:
        if not kw.get("column"):
            raise
        return math.nan, str(e)
    model = engines.pbd().build_model(case)
    x, status = solved_equilibrium(model)
    if x is None:
        return math.nan, status
    sites = follower_field(np.asarray(model.reference), x, np.asarray(model.kind))
    nu = nu_gauge(sites.points, sites.u, case.gauge, kw.get("axis", 0))
    if not math.isfinite(nu):
        return nu, ("ν_gauge undefined: the gauge's strain along the pull is negligible against its largest "
                    f"strain (k = {case.k}: the rule carries the gauge rigidly along the pull, or strains it far "
                    "more across)")
    return nu, status


def roller_nu(config: Config, specimen: Specimen, **kw) -> float:
    """ν_gauge of the PBD equilibrium under roller-grip tension (NaN where
    there is none; `roller_result` says why)."""
    return roller_result(config, specimen, **kw)[0]


def rotation_case(config: Config, specimen: Specimen, fem: bool = False) -> Case:
    """The specimen held at four corner points only, each its own leader
    region, for a rigid rotation of the leaders about the centre. PBD: the
    body's four extreme sites (least and largest x + y and x - y), each
    alone in its box; FEM (`fem`): the rectangle's corner points (the FEM
    answer does not depend on the lattice)."""
    W, H = specimen.width, specimen.height
    lat = LATTICE_PARAMS[config.lattice]
    base = dict(description=f"Rigid rotation of the corners of {W:g} x {H:g}.", shape=Rectangle(W, H), lattice=lat,
                neighbours=config.neighbours, rule=config.rule_of(), steps=1,
                fem=FEMSettings(nu=specimen.nu, order=specimen.order, h=specimen.h))
    name = f"calibration_rotation_{config.lattice}_{config.neighbourhood}_{config.label}"
    if fem:
        inf = math.inf
        boxes = (Box(xmax=0.0, ymax=0.0), Box(xmin=W, ymax=0.0), Box(xmax=0.0, ymin=H), Box(xmin=W, ymin=H))
        return Case(name=name, leaders=tuple(LeaderRegion(f"corner{i}", b) for i, b in enumerate(boxes)), **base)
    probe = engines.pbd().build_model(Case(name=name, leaders=(LeaderRegion("probe", Box(xmax=BAND)),), **base))
    ref = np.asarray(probe.reference, dtype=float)[: probe.n_body]
    s, d = ref[:, 0] + ref[:, 1], ref[:, 0] - ref[:, 1]
    picks = (np.argmin(s), np.argmax(d), np.argmin(d), np.argmax(s))
    t = 0.1 * lat.a
    regs = tuple(LeaderRegion(f"corner{i}", Box(xmin=ref[j, 0] - t, xmax=ref[j, 0] + t, ymin=ref[j, 1] - t,
                                                 ymax=ref[j, 1] + t)) for i, j in enumerate(picks))
    return Case(name=name, leaders=regs, **base)


def corner_rotation(points, angle: float, finite: bool) -> np.ndarray:
    """Displacements (4, 2) of the corner points (4, 2) for a rotation by
    `angle` (radians) about their centre: R(angle) - I if `finite`, else its
    linearisation angle (-y, x)."""
    p = np.asarray(points, dtype=float)
    p = p - 0.5 * (p.min(axis=0) + p.max(axis=0))
    if finite:
        R = np.array([[math.cos(angle), -math.sin(angle)], [math.sin(angle), math.cos(angle)]])
        return p @ R.T - p
    return angle * np.stack([-p[:, 1], p[:, 0]], axis=1)


def bond_strain(model, x, linear: bool) -> float:
    """Largest strain of a follower's bonds to body sites: e . (u_k - u_j)
    / |e|^2 (the linearised strain, zero for an infinitesimal rotation) if
    `linear`, else | |x_k - x_j| / |e| - 1 |. Bonds to frame sites are left
    out: a frame site copies its body site's displacement, a translation,
    so under a rotation its bond is strained whether or not the body is
    (the elastic rule's body turns rigidly, its hexagonal frame bonds read
    0.577 θ; the vote rules' largest strain is on a body bond anyway)."""
    nbh = model.neighbours
    ref = np.asarray(model.reference, dtype=float)
    fol = (np.asarray(model.kind)[nbh.rows] == FOLLOWER) & (np.asarray(nbh.indices) < model.n_body)
    e = ref[nbh.indices] - ref[nbh.rows]
    if linear:
        du = (x - ref)[nbh.indices] - (x - ref)[nbh.rows]
        s = np.sum(e * du, axis=1) / np.sum(e * e, axis=1)
    else:
        d = x[nbh.indices] - x[nbh.rows]
        s = np.hypot(d[:, 0], d[:, 1]) / np.hypot(e[:, 0], e[:, 1]) - 1.0
    return float(np.abs(s[fol]).max()) if fol.any() else math.nan


def rotation_columns(config: Config, specimen: Specimen) -> dict:
    """The strain a rigid rotation of the leaders (four corner points) leaves
    in the body: PBD per radian at a small angle (linearised bond strain)
    and at 30 degrees (bond stretch); FEM (linear, the specimen's settings)
    the largest |strain| per radian at the small angle (zero up to rounding:
    linear elasticity is objective to first order) and at 30 degrees (not
    zero: it is objective only to first order)."""
    case = rotation_case(config, specimen)
    model = engines.pbd().build_model(case)
    ref = np.asarray(model.reference, dtype=float)[: model.n_body]
    reg = np.asarray(model.leader_region)[: model.n_body]
    corners = np.array([ref[reg == k][0] for k in range(4)])
    out = {}
    xs, status = solved_equilibrium(model, corner_rotation(corners, ROTATION_SMALL, False))
    xf = solved_equilibrium(model, corner_rotation(corners, ROTATION_FINITE, True))[0] if xs is not None else None
    out["rotation_strain_small"] = bond_strain(model, xs, True) / ROTATION_SMALL if xs is not None else math.nan
    out["rotation_strain_30"] = bond_strain(model, xf, False) if xf is not None else math.nan
    if xs is None or status != "ok":
        out["roller_status"] = status
    fcase = rotation_case(config, specimen, fem=True)
    W, H = specimen.width, specimen.height
    pts = np.array([(0.0, 0.0), (W, 0.0), (0.0, H), (W, H)])
    for key, ang, fin in (("rotation_strain_small_fem", ROTATION_SMALL, False),
                          ("rotation_strain_30_fem", ROTATION_FINITE, True)):
        sol = engines.fem_solve_case(fcase, leader_displacements=corner_rotation(pts, ang, fin))
        s = engines.fem_largest_strain(sol)
        out[key] = s if fin else s / ang
    return out
