"""Where the Poisson rule inverts the body: the bound on its K.

The rule's step is x-barycentre, then y_j += K u_x,j da_j. The x
components never read y, so the follower iteration converges for every K
(its spectral radius is the barycentre's, whatever K is) and a large K does
not diverge: it folds the body. At the relaxed state (the exact
equilibrium, `fixed_point.equilibrium`) u_x does not depend on K and u_y is
affine in it,

    u(K) = u(0) + K v,    v = (0, v_y),

so on every triangle of the lattice (`triangulation.triangulate`) the deformed
signed area is affine in K too (v has no x part, so the K^2 term is
exactly zero):

    A(K) = A_ref * (J_0 + K J_1),   J the area ratio (det F of the triangle).

A triangle flips where J_0 + K J_1 reaches 0, at K = J_0 / (-J_1) for
J_1 < 0. `poisson_k_bound` is the smallest such K over the triangles and
over the load levels s in (0, 1] of a proportional leader program (the
relaxed state at load s is s times the one at full load: J at load s is
1 + s (tr G) + s^2 det G of each triangle's displacement gradient G, again
affine in K); beyond it the relaxed state has a triangle turned inside out.
Triangles already flipped or collapsed at K = 0 (the barycentre's own
relaxed state; area ratio at most `DEGENERATE`, e.g. the literal vote
folding a honeycomb chain onto a line with no leader moving) are left out:
K does not cause them.

The bound belongs to the case (its specimen, lattice and pull), not to
the rule (docs/model.md, "How large K may be").
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from . import elastic, fixed_point, rules, triangulation
from .model import PBDModel


@dataclass(frozen=True)
class KBound:
    """The Poisson K beyond which the relaxed state inverts a triangle.

    K : the bound (inf: no K inverts the body)
    load : the load level s in (0, 1] where the first triangle flips
    where : (2,) the reference centroid of that triangle
    n_triangles : triangles of the lattice's triangulation checked
    """

    K: float
    load: float
    where: tuple[float, float]
    n_triangles: int


def _cross(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    return p[:, 0] * q[:, 1] - p[:, 1] * q[:, 0]


#: Area ratio at or below which a triangle counts as already collapsed at
#: K = 0 (round-off of an exactly degenerate one is ~1e-15).
DEGENERATE = 1e-9


def area_ratios(model: PBDModel, positions: np.ndarray, triangles: np.ndarray | None = None) -> np.ndarray:
    """Signed deformed / reference area (T,) of every triangle of the body:
    det F of the piecewise-affine map; <= 0 where a triangle has flipped."""
    T = triangulation.triangulate(model).triangles if triangles is None else triangles
    P = model.reference
    X = np.asarray(positions, dtype=float)
    ref = _cross(P[T[:, 1]] - P[T[:, 0]], P[T[:, 2]] - P[T[:, 0]])
    cur = _cross(X[T[:, 1]] - X[T[:, 0]], X[T[:, 2]] - X[T[:, 0]])
    return cur / ref


def _with_K(model: PBDModel, K: float) -> PBDModel:
    case = model.case
    return replace(model, case=replace(case, rule=replace(case.rule, K=float(K))))


def load_levels(case) -> np.ndarray:
    """The load levels s (ascending, 1 last) of the case's leader program
    if it is proportional (every step's leader displacements are s times the
    final ones, the leader set fixed), else just [1]."""
    final = np.asarray(case.leader_displacements(case.steps), dtype=float).ravel()
    nn = float(final @ final)
    if not nn > 0 or any(r.release_step is not None for r in case.leaders):
        return np.ones(1)
    ts = np.arange(1, min(case.steps, case.loading_steps + 1) + 1)
    D = np.array([np.asarray(case.leader_displacements(int(t)), dtype=float).ravel() for t in ts])
    s = D @ final / nn
    if not np.allclose(D, np.outer(s, final), rtol=0, atol=1e-12 * np.sqrt(nn)):
        return np.ones(1)
    s = np.unique(s[(s > 0) & (s <= 1)])
    return s if len(s) and s[-1] == 1.0 else np.append(s, 1.0)


def poisson_k_bound(model: PBDModel) -> KBound | None:
    """The smallest K at which the relaxed state of `model`'s case flips a
    lattice triangle (see the module docstring); None where the bound is not
    defined: a rule without the lateral coupling, a case with fracture (no
    fixed relaxed state: bonds break along the path) or one whose relaxed
    state does not exist (followers connected to no leader)."""
    case = model.case
    if not rules.lookup(case.rule).lateral or not rules.has_exact_equilibrium(case):
        return None
    nb = model.n_body
    P = model.reference[:nb]
    try:
        u0 = fixed_point.equilibrium(_with_K(model, 0.0))[:nb] - P
        v = fixed_point.equilibrium(_with_K(model, 1.0))[:nb] - P - u0
    except ValueError:  # no relaxed state (followers cut off from every leader): nothing to bound
        return None
    v[:, 0] = 0.0  # exactly zero already: the x solve never reads K
    T = triangulation.triangulate(model).triangles
    if not len(T):
        return KBound(float("inf"), 1.0, (float("nan"), float("nan")), 0)
    e1, e2 = P[T[:, 1]] - P[T[:, 0]], P[T[:, 2]] - P[T[:, 0]]
    a1, a2 = u0[T[:, 1]] - u0[T[:, 0]], u0[T[:, 2]] - u0[T[:, 0]]
    b1, b2 = v[T[:, 1]] - v[T[:, 0]], v[T[:, 2]] - v[T[:, 0]]
    ref = _cross(e1, e2)
    lin = (_cross(e1, b2) + _cross(b1, e2)) / ref
    quad = (_cross(a1, b2) + _cross(b1, a2)) / ref
    best = (float("inf"), 1.0, -1)
    for s in load_levels(case):
        j0 = _cross(e1 + s * a1, e2 + s * a2) / ref
        j1 = s * lin + s * s * quad
        k = np.full(len(T), np.inf)
        flips = (j0 > DEGENERATE) & (j1 < 0)
        k[flips] = j0[flips] / -j1[flips]
        i = int(np.argmin(k))
        if k[i] < best[0]:
            best = (float(k[i]), float(s), i)
    c = P[T[best[2]]].mean(axis=0) if best[2] >= 0 else np.full(2, np.nan)
    return KBound(best[0], best[1], (float(c[0]), float(c[1])), len(T))


def _beyond(model: PBDModel, b: KBound | None) -> str | None:
    K = float(model.case.rule.K)
    if b is None or K < b.K:
        return None
    at = "at full load" if b.load == 1.0 else f"at {b.load:.3g} of the load"
    return (f"rule.K = {K:g} is beyond {b.K:.4g}, the K at which the relaxed state of case {model.case.name!r} turns "
            f"a lattice triangle inside out (near ({b.where[0]:.1f}, {b.where[1]:.1f}) {at}: the lateral coupling "
            "folds the body, it does not diverge)")


def beyond_bound(model: PBDModel) -> str | None:
    """Where the case's Poisson K is at or beyond `poisson_k_bound`, one
    sentence naming K, the bound and why; else None."""
    return _beyond(model, poisson_k_bound(model))


def check_poisson_k(model: PBDModel) -> KBound | None:
    """ValueError (one line: the K, the bound and why) where the case's
    Poisson K reaches `poisson_k_bound`; returns the bound (None where not
    defined)."""
    b = poisson_k_bound(model)
    msg = _beyond(model, b)
    if msg is not None:
        raise ValueError(f"{msg}; accepted: rule.K < {b.K:.4g}, or --allow-inversion")
    return b
