"""Helpers of the PBD tests: small cases built in place, and a plain
per-site transcription of DESIGN.md's step to check the engine against
(deliberately slow and literal: loops over sites and their neighbours)."""

import math

import numpy as np
import pytest

from pbd_vs_fem.case import Case, LeaderRegion, Lattice, Program
from pbd_vs_fem.geometry import Box, Rectangle
from pbd_vs_fem.pbd import fast

#: Marks a test of a compiled path itself (numba): skipped on an install
#: without it, or with numba hidden (tests/pbd/conftest.py).
needs_numba = pytest.mark.skipif(not fast.available(), reason="numba is not installed (the [fast] extra)")


def tensile(lattice=None, w=10.0, h=6.0, v=(0.5, 0.0), ramp=10, steps=30, **kw):
    """A rectangle clamped on the left (x <= 0) and pulled on the right."""
    lattice = lattice or Lattice("square")
    return Case(
        name="tensile_test",
        description="test case",
        shape=Rectangle(w, h),
        lattice=lattice,
        leaders=(
            LeaderRegion("left", Box(xmax=1e-6)),
            LeaderRegion("right", Box(xmin=w - 0.9), Program(v, ramp)),
        ),
        steps=steps,
        **kw,
    )



def reference_step(model, positions, broken, t):
    """One Jacobi step t-1 -> t; returns (positions, broken)."""
    case = model.case
    x0 = model.reference
    nbh = model.neighbours
    nb = model.n_body
    x_prev = np.array(positions, dtype=float)
    broken = np.array(broken, dtype=bool)
    lead = model.leaders_at(t)
    disp = case.leader_displacements(t)
    # 1. intermediate configuration
    xi = x_prev.copy()
    for j in range(nb):
        if lead[j]:
            xi[j] = x0[j] + disp[model.leader_region[j]]
    # fracture: bonds whose intermediate length exceeds their shell threshold
    if case.fracture is not None:
        t1 = case.fracture.first_shell
        t2 = case.fracture.second_shell if case.fracture.second_shell is not None else t1
        new = broken.copy()
        lead0 = model.leader_region >= 0
        for b in range(nbh.nnz):
            j, k = nbh.rows[b], nbh.indices[b]
            thr = t1 if nbh.shell[b] == 1 else t2
            if not case.fracture.leader_bonds and (lead0[j] or lead0[k]):
                continue
            dx, dy = xi[k] - xi[j]
            d = {"euclidean": math.hypot(dx, dy), "squared": dx * dx + dy * dy,
                 "manhattan": abs(dx) + abs(dy)}[case.fracture.distance]
            if not broken[b] and d > thr:
                new[b] = True
                if nbh.partner[b] >= 0:
                    new[nbh.partner[b]] = True
        broken = new
    s = case.fracture.s if case.fracture is not None else 1.0
    # 2. followers
    xn = xi.copy()
    rule = case.rule
    for j in range(nb):
        if lead[j]:
            continue
        votes, weights = [], []
        for b in range(nbh.indptr[j], nbh.indptr[j + 1]):
            k = nbh.indices[b]
            if broken[b]:
                base = x0[j] if case.fracture.fictitious == "reference" else x_prev[j]
                p = base + s * (x0[k] - x0[j])  # fictitious point
            else:
                p = xi[k]
            vote = p + (x0[j] - x0[k]) if rule.anchored else p
            w = math.dist(p, xi[j]) if rule.name == "distance_weighted" else 1.0
            votes.append(vote)
            weights.append(w)
        votes, weights = np.array(votes), np.array(weights)
        xn[j] = (weights[:, None] * votes).sum(axis=0) / weights.sum()
        if rule.name == "poisson":
            xn[j, 1] += rule.K * (xn[j, 0] - x0[j, 0]) * model.da[j]
    # 3. frame
    F = model.frame_matrix.tocsr()
    label = _pieces(model, broken) if broken.any() else None
    for f in range(model.n_frame):
        cols = list(F.indices[F.indptr[f] : F.indptr[f + 1]])
        if label is not None and len(cols) > 1:
            cols = _still_together(model, broken, label, nb + f, cols)
        if case.frame.rule == "static":
            xn[nb + f] = x0[nb + f]  # the frame at rest
            continue
        xn[nb + f] = x0[nb + f] + np.mean([xn[c] - x0[c] for c in cols], axis=0)
    return xn, broken


def _pieces(model, broken):
    """Connected pieces of the body through intact bonds (a label per site)."""
    nbh, nb = model.neighbours, model.n_body
    label = list(range(nb))

    def root(i):
        while label[i] != i:
            i = label[i]
        return i

    for b in range(nbh.nnz):
        j, k = int(nbh.rows[b]), int(nbh.indices[b])
        if k < nb and not broken[b]:
            label[root(j)] = root(k)
    return [root(i) for i in range(nb)]


def _still_together(model, broken, label, f, cols):
    """The frame site f's assigned sites still together with its anchor (the
    one whose piece holds the most intact bonds to f; ties: lowest site)."""
    nbh = model.neighbours

    def score(j):
        return sum(1 for b in range(nbh.nnz) if nbh.indices[b] == f and not broken[b] and label[nbh.rows[b]] == label[j])

    anchor = sorted(cols, key=lambda j: (-score(j), j))[0]

    def bond(a, j):
        for b in range(nbh.indptr[a], nbh.indptr[a + 1]):
            if nbh.indices[b] == j:
                return b
        return None

    keep = []
    for j in cols:
        b = bond(anchor, j)
        if j == anchor or (b is not None and not broken[b]) or (b is None and label[j] == label[anchor]):
            keep.append(j)
    return keep
