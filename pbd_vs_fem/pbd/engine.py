"""The Jacobi time step, relaxation runs and the exact equilibrium.

One step t-1 -> t (DESIGN.md):

1. leaders move to x0 + u(t): the intermediate configuration;
2. every follower takes its rule's position from its neighbours in that
   intermediate configuration, all at once (one sparse product);
3. every frame site moves by the mean displacement of its assigned body
   site(s) at t.

Internally the engine iterates on displacements u = x - x0 (anchored votes
then need no source term, and the undeformed lattice is exactly at rest).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy.sparse import _sparsetools

from . import elastic_neohookean, fracture, rules
from .energy import pe1 as _pe1
from .energy import pe2 as _pe2
from .model import PBDModel


@dataclass(frozen=True, eq=False)
class State:
    """The configuration after step `t`.

    Attributes
    ----------
    t : int, the step number (0: the reference configuration)
    positions : (N, 2) site positions
    broken : (nnz,) bool, the broken bonds (all False without fracture)
    """

    t: int
    positions: np.ndarray
    broken: np.ndarray


def initial_state(model: PBDModel) -> State:
    """The reference configuration at step 0."""
    return State(0, model.reference.copy(), np.zeros(model.neighbours.nnz, dtype=bool))


@dataclass(frozen=True, eq=False)
class Trajectory:
    """The saved steps of a run.

    Attributes
    ----------
    steps : (S,) int, the saved step numbers (0 first, the last step last)
    positions : (S, N, 2)
    pe1, pe2 : (S, N) pseudo-energies at those steps
    broken : (S,) int, number of broken bonds (unordered pairs) at each
    seconds : float, wall time of the stepping
    state : the final `State` (its positions are a view of the last row of `positions`)
    converged : whether the run stopped on the PE2 tolerance
    break_step : (nnz,) int, the step each bond broke at (-1: intact), or None
    """

    steps: np.ndarray
    positions: np.ndarray
    pe1: np.ndarray
    pe2: np.ndarray
    broken: np.ndarray
    seconds: float
    state: State
    converged: bool = False
    break_step: np.ndarray | None = None

    def broken_at(self, step: int) -> np.ndarray:
        """Bonds (nnz,) broken by the end of `step` (bonds break for good)."""
        if self.break_step is None:
            raise ValueError("this trajectory holds no break steps")
        return (self.break_step >= 0) & (self.break_step <= int(step))


def _matvec(W: sp.csr_matrix, x: np.ndarray, out: np.ndarray) -> None:
    """out += W @ x for contiguous float64 vectors, without temporaries.

    One coordinate at a time: scipy's single-vector kernel is markedly
    faster than its multi-vector one on (N, 2) data, and the second pass
    finds the operator in cache.
    """
    if not (x.flags.c_contiguous and out.flags.c_contiguous):
        raise ValueError("internal: _matvec needs contiguous arrays")
    _sparsetools.csr_matvec(W.shape[0], W.shape[1], W.indptr, W.indices, W.data, x, out)


#: Step backends: 'auto' (the default: the fused kernels from
#: `auto_kernel_min_sites` sites on, scipy below), 'numba' (fused kernels of
#: `kernels` wherever they cover the case), or 'scipy' (the sparse products:
#: the reference, and the path of any case the kernels do not cover).
BACKENDS = ("auto", "numba", "scipy")
#: Below this many sites 'auto' steps with scipy. Loading numba and the
#: cached kernels costs a process about 0.4-0.6 s once, more than the paper's
#: specimens (10^2 to 10^4 sites, a few hundred to 2650 steps) spend stepping
#: with scipy. Measured at 20 732 sites, loads 5-9 on 2 cores (ms/step, the
#: serial kernels against scipy; benchmarks/bench_pbd.py ``--only small``):
#: distance-weighted 0.69 / 2.48, 0.79 / 3.18; fracture 0.89 / 1.86,
#: 1.46 / 3.30; barycentre 0.26 / 0.25, 0.41 / 0.32: a uniform rule (CSR
#: products need no weights) gains from `UNIFORM_KERNEL_MIN_SITES` on.
KERNEL_MIN_SITES = 20_000
#: 'auto' takes the kernels for the barycentre and Poisson rules without
#: fracture from this many sites on: at 101 757 sites the serial kernel and
#: scipy were level (1.04 / 1.11, 0.60 / 0.64 ms), at 10^6 the kernels ahead
#: (14.9 / 31.7, 23.1 / 38.6 ms).
UNIFORM_KERNEL_MIN_SITES = 100_000


def auto_kernel_min_sites(case) -> int:
    """The size from which backend 'auto' steps `case` with the kernels."""
    uniform = case.fracture is None and case.rule.name in ("barycentre", "poisson")
    return UNIFORM_KERNEL_MIN_SITES if uniform else KERNEL_MIN_SITES


class Engine:
    """Stepping machinery of one model: the operator, built once, and
    work buffers. `advance` is the whole step; `step` and `run` use it.

    Displacements are held as (2, N) arrays (x row, y row), so that each
    coordinate is one contiguous vector for the sparse product.

    `backend` 'numba' steps with the fused kernels of `pbd.kernels` where
    they cover the case (`kernel` is then set), else with scipy; 'scipy'
    always uses the sparse products; 'auto' (default) is 'numba' from
    `auto_kernel_min_sites` sites on and 'scipy' below.
    """

    def __init__(self, model: PBDModel, broken: np.ndarray | None = None, backend: str = "auto"):
        if backend not in BACKENDS:
            raise ValueError(f"unknown backend {backend!r}; accepted: {', '.join(BACKENDS)}")
        case = model.case
        self.model = model
        self.rule = case.rule.name
        self.spec = rules.lookup(case.rule)
        self.anchored = bool(case.rule.anchored)
        self.K = case.poisson_K
        self.fracture = case.fracture
        nbh = model.neighbours
        self.nbh = nbh
        self.nb = model.n_body
        self.s = float(self.fracture.s) if self.fracture is not None else 1.0
        self.broken = np.zeros(nbh.nnz, bool) if broken is None else np.array(broken, dtype=bool)
        # the step each bond broke at (-1: intact; 0: broken before this
        # engine); held only where a bond can break or is broken
        self._break_step = None
        if self.fracture is not None or self.broken.any():
            self._break_step = np.full(nbh.nnz, -1, dtype=np.int32)
            self._break_step[self.broken] = 0
        self.distance = self.fracture.distance if self.fracture is not None else "euclidean"
        self.fictitious = self.fracture.fictitious if self.fracture is not None else "neutral"
        self.dynamic = not self.spec.linear
        self.source = None
        # (n_regions, 2): the components each leader region prescribes; a
        # roller grip's other component is the rule's, as at a follower
        self.cmask = prescribed(case)
        # the elastic rule: one stacked (2 n_body, 2 N) operator, rebuilt when bonds break
        self.stiff = rules.elastic_stiffness(model) if self.spec.weights == "stiffness" else None
        # the elastic rule on a finite-strain energy: its own nonlinear follower step
        finite = self.stiff is not None and rules.elastic_model(case.rule).finite_strain
        self.finite = elastic_neohookean.Stepper(model) if finite else None
        if finite:
            backend = "scipy"
        if backend == "auto":
            backend = "numba" if model.n_sites >= auto_kernel_min_sites(case) else "scipy"
        covered = backend == "numba" and self.stiff is None and self.cmask.all()
        self.kernel = None
        if covered:
            from . import kernels  # numba loads on first use, not on import

            self.kernel = kernels.stepper(model, self.broken, self._break_step if self.fracture is not None else None)
        self._lead_masks: dict[tuple, np.ndarray] = {}
        if self.kernel is None:
            self._scipy_operator()
            if backend == "numba" and self.stiff is not None and self.fracture is None and self.cmask.all():
                # the elastic rule's fused step around its operator (pbd/kernels.py)
                from . import kernels

                self.kernel = kernels.ElasticStepper(model, self.A, self.source)
        self.F = model.frame_matrix.tocsr()
        # frame sites shared by several body sites leave a crack's gap
        self._frame_split = self.fracture is not None and fracture.has_shared_frame(model)
        if self._frame_split and self.broken.any():
            self._set_frame(fracture.frame_operator(model, self.broken))
        self._leaders_cache: dict[tuple, tuple] = {}
        self._follower_ops: dict[int, tuple] = {}  # `_follower_rows`, per leader set
        self._diff = None  # bond difference operator of the distance weights
        self._rownorm = None  # 1 / row sums when the data holds raw weights

    def _scipy_operator(self):
        """The scipy path's operator (the kernels need none of it)."""
        model = self.model
        self.lay = rules.layout(model, self.fracture is not None)
        if self.fracture is not None:
            self.threshold = fracture.thresholds(model)
        data = np.empty(len(self.lay.indices))
        self.W = sp.csr_matrix((data, self.lay.indices, self.lay.indptr), shape=self.lay.shape, copy=False)
        # scipy may copy on construction; keep a handle on the live data array
        self.data = self.W.data
        if self.stiff is not None:
            self._sbuf = np.empty(2 * self.nb)
            self._rollers = self._roller_sites(0)
            self._roller_t = {}
            self._refill_elastic()
        elif not self.dynamic:
            self._refill(None)

    def _distance_weights(self, u):
        """Distance weights for the unbroken distance-weighted rule, written
        unnormalised straight into the operator's data; the row sums are
        divided out of the product instead (an n-vector, not an nnz one).
        The bond vectors come from one sparse difference operator."""
        nbh = self.nbh
        if self._diff is None:
            nnz = nbh.nnz
            cols = np.empty(2 * nnz, dtype=nbh.indices.dtype)
            cols[0::2], cols[1::2] = nbh.indices, nbh.rows
            data = np.tile([1.0, -1.0], nnz)
            ptr = np.arange(0, 2 * nnz + 1, 2, dtype=nbh.indices.dtype)
            self._diff = sp.csr_matrix((data, cols, ptr), shape=(nnz, self.model.n_sites))
            self._gx = np.empty(nnz)
            self._gy = np.empty(nnz)
            self._ex = np.ascontiguousarray(nbh.vector[:, 0])
            self._ey = np.ascontiguousarray(nbh.vector[:, 1])
        gx, gy = self._gx, self._gy
        gx[:] = self._ex
        _matvec(self._diff, u[0], gx)
        gy[:] = self._ey
        _matvec(self._diff, u[1], gy)
        np.hypot(gx, gy, out=self.data)
        rs = np.add.reduceat(self.data, nbh.indptr[:-1])
        if not (rs > 0).all():
            self._rownorm = None
            self._refill(u)
            return
        self._rownorm = 1.0 / rs
        if not self.anchored:
            src = np.empty((2, self.nb))
            src[0] = np.add.reduceat(self.data * self._ex, nbh.indptr[:-1]) * self._rownorm
            src[1] = np.add.reduceat(self.data * self._ey, nbh.indptr[:-1]) * self._rownorm
            self.source = src
        else:
            self.source = None

    def _refill_elastic(self):
        from . import elastic

        st = self.stiff
        eb = elastic.broken_edges(st, self.nbh, self.broken) if self.broken.any() else None
        ref = self.model.reference
        vec = ref[st.cols] - ref[st.rows] if eb is not None and self.s != 1.0 else None
        self.A, src = elastic.step_operator(
            st, self.model.n_sites, float(self.model.case.rule.damping), vec, eb, self.s, self._rollers
        )
        self.source = src

    def _roller_sites(self, t: int):
        """(n_body, 2) prescribed components of the sites leading at step t,
        or None where no roller grip leads."""
        cm = self.cmask
        if cm.all():
            return None
        lead = self.model.leaders_at(t)
        out = np.zeros((self.nb, 2), dtype=bool)
        lid = np.flatnonzero(lead)
        out[lid] = cm[self.model.leader_region[lid]]
        return out if (out.sum(axis=1) == 1).any() else None

    def _refill(self, u_int):
        raw = rules.raw_weights(self.rule, self.nbh, None if u_int is None else u_int.T, self.broken, self.s)
        src = rules.fill(
            self.nbh, self.lay, raw, self.anchored, self.data,
            self.broken if self.fracture is not None else None, self.s, self.fictitious,
        )
        self.source = None if src is None else np.ascontiguousarray(src.T)

    @property
    def break_step(self) -> np.ndarray:
        """(nnz,) int32, the step each bond broke at (-1: intact; 0: broken
        before this engine); a new array of -1 where no bond can break."""
        if self._break_step is None:
            return np.full(self.nbh.nnz, -1, dtype=np.int32)
        return self._break_step

    def leaders_key(self, t: int) -> tuple:
        """Which leader regions still lead at step t."""
        return tuple(r.release_step is None or t < r.release_step for r in self.model.case.leaders)

    def leaders(self, t: int):
        """Indices and region of the sites leading at step t (cached per set)."""
        key = self.leaders_key(t)
        hit = self._leaders_cache.get(key)
        if hit is None:
            mask = self.model.leaders_at(t)
            idx = np.flatnonzero(mask)
            reg = self.model.leader_region[idx]
            # Leader regions are usually a few contiguous index ranges (grips,
            # edge columns in x-major order): slices beat fancy indexing.
            cut = np.flatnonzero((np.diff(idx) != 1) | (np.diff(reg) != 0)) + 1
            starts = np.concatenate([[0], cut]) if len(idx) else np.zeros(0, int)
            ends = np.concatenate([cut, [len(idx)]]) if len(idx) else np.zeros(0, int)
            runs = [(int(idx[a]), int(idx[b - 1]) + 1, int(reg[a])) for a, b in zip(starts, ends)]
            hit = (idx, reg, runs if len(runs) <= 32 else None)
            self._leaders_cache[key] = hit
        return hit

    def _set_leaders(self, u, runs, lidx, values):
        """u[:, leaders] = values, where values is (n_regions, 2) per region
        (runs given) or (2, n_leaders) per site."""
        cm = self.cmask
        if runs is not None:
            for a, b, r in runs:
                if cm[r, 0]:
                    u[0, a:b] = values[r, 0]
                if cm[r, 1]:
                    u[1, a:b] = values[r, 1]
        elif cm.all():
            u[:, lidx] = values
        else:
            lreg = self.model.leader_region[lidx]
            for c in (0, 1):
                m = cm[lreg, c]
                u[c, lidx[m]] = values[c, m]

    def advance(self, u: np.ndarray, out: np.ndarray, t: int, disp: np.ndarray | None = None) -> int:
        """One step into step `t`: read displacements `u` (2, N) at t-1,
        write `out` (2, N) at t.

        `u` serves as the intermediate configuration and is restored before
        return; `disp` (n_regions, 2) overrides the leaders' displacement.
        Returns the number of bonds broken at this step.
        """
        nb = self.nb
        lidx, lreg, runs = self.leaders(t)
        if disp is None:
            disp = self._displacement(t)
        if runs is not None:
            saved = [(u[0, a:b].copy(), u[1, a:b].copy()) for a, b, _ in runs]
        else:
            saved = u[:, lidx].copy()
        # 1. the intermediate configuration
        self._set_leaders(u, runs, lidx, disp if runs is not None else disp[lreg].T)
        if self.kernel is not None:
            # 2. and 3. in one fused pass (pbd/kernels.py)
            # (the kernel writes the break steps of the bonds it breaks)
            newly = self.kernel(u, out, self._lead_mask(t, lidx), t)
            if newly:
                if self._frame_split:
                    # the frame of this step follows the sides still bonded
                    self._set_frame(fracture.frame_operator(self.model, self.broken))
                    for c in (0, 1):
                        of = out[c, self.nb:]
                        of.fill(0.0)
                        _matvec(self.F, out[c, : self.nb], of)
            self._restore(u, runs, lidx, saved)
            return newly
        newly = 0
        if self.stiff is not None and not self.cmask.all():
            key = self.leaders_key(t)
            if key not in self._roller_t:
                self._roller_t[key] = self._roller_sites(t)
            r = self._roller_t[key]
            if (r is None) != (self._rollers is None) or (r is not None and not np.array_equal(r, self._rollers)):
                self._rollers = r
                self._refill_elastic()
        if self.fracture is not None:
            hit = fracture.newly_broken(self.nbh, u.T, self.broken, self.threshold, self.distance)
            if hit.any():
                self.broken |= hit
                self._break_step[hit] = t
                newly = int(hit.sum())
                if self.stiff is not None:
                    self._refill_elastic()
                elif not self.dynamic:
                    self._refill(None)
                if self._frame_split:
                    self._set_frame(fracture.frame_operator(self.model, self.broken))
        if self.dynamic:
            if self.fracture is None:
                self._distance_weights(u)
            else:
                self._refill(u)
        # 2. all followers at once: out = W u_int + c
        if self.finite is not None:
            self.finite(u, out, t)
        elif self.stiff is not None:
            buf = self._sbuf
            if self.source is None:
                buf.fill(0.0)
            else:
                buf[:] = self.source
            _matvec(self.A, u.reshape(-1), buf)
            out[0, :nb] = buf[:nb]
            out[1, :nb] = buf[nb:]
        if self.stiff is None:
            W = self.W if self.dynamic or self.fracture is not None else self._follower_rows(lidx, lreg)
        for c in (0, 1) if self.stiff is None else ():
            ob = out[c, :nb]
            if self._rownorm is not None:
                ob.fill(0.0)
                _matvec(W, u[c], ob)
                ob *= self._rownorm
                if self.source is not None:
                    ob += self.source[c]
                continue
            if self.source is None:
                ob.fill(0.0)
            else:
                ob[:] = self.source[c]
            _matvec(W, u[c], ob)
        if self.spec.lateral:
            # overflow is reported as a ValueError by the caller's finiteness check
            with np.errstate(over="ignore", invalid="ignore"):
                out[1, :nb] += self.K * self.model.da * out[0, :nb]
        self._set_leaders(out, runs, lidx, disp if runs is not None else disp[lreg].T)
        # 3. the frame follows its assigned body sites
        if self.F.shape[0]:
            for c in (0, 1):
                of = out[c, nb:]
                of.fill(0.0)
                _matvec(self.F, out[c, :nb], of)
        if runs is not None:
            for (a, b, _), (sx, sy) in zip(runs, saved):
                u[0, a:b], u[1, a:b] = sx, sy
        else:
            u[:, lidx] = saved
        return newly

    def _follower_rows(self, lidx: np.ndarray, lreg: np.ndarray) -> sp.csr_matrix:
        """`W` without the rows of the sites leading now in both components
        (cached per set of leaders; for an operator that does not change):
        the step overwrites those rows with the leaders' programs, so their
        products were thrown away (2 449 of astm_square's 6 701 rows). The
        other rows are W's own, so the step's result is the same, bit for
        bit."""
        # `leaders` hands out one array per set of leaders: held here, its id is the set's
        hit = self._follower_ops.get(id(lidx))
        if hit is not None and hit[0] is lidx:
            return hit[1]
        W = self.W
        keep = np.ones(W.shape[0], dtype=bool)
        keep[lidx[self.cmask[lreg].all(axis=1)]] = False
        counts = np.diff(W.indptr)
        indptr = np.zeros(W.shape[0] + 1, dtype=W.indptr.dtype)
        np.cumsum(counts * keep, out=indptr[1:])
        entries = np.repeat(keep, counts)
        Wf = sp.csr_matrix((W.data[entries], W.indices[entries], indptr), shape=W.shape)
        self._follower_ops[id(lidx)] = (lidx, Wf)
        return Wf

    def _set_frame(self, F: sp.csr_matrix) -> None:
        """Use frame operator `F` from now on (on both paths)."""
        self.F = F
        if self.kernel is not None:
            self.kernel.__self__.set_frame(F)  # the kernels' prepared arguments

    def _lead_mask(self, t: int, lidx: np.ndarray) -> np.ndarray:
        """(n_body,) uint8, 1 at the sites leading at step t (cached per set)."""
        key = tuple(r.release_step is None or t < r.release_step for r in self.model.case.leaders)
        m = self._lead_masks.get(key)
        if m is None:
            m = np.zeros(self.nb, dtype=np.uint8)
            m[lidx] = 1
            self._lead_masks[key] = m
        return m

    @staticmethod
    def _restore(u, runs, lidx, saved):
        if runs is not None:
            for (a, b, _), (sx, sy) in zip(runs, saved):
                u[0, a:b], u[1, a:b] = sx, sy
        else:
            u[:, lidx] = saved

    def _displacement(self, t: int) -> np.ndarray:
        """The leaders' programs at step t; after the last move it is constant."""
        case = self.model.case
        tt = min(t, case.loading_steps + 1) if all(r.program.table is None for r in case.leaders) else t
        if getattr(self, "_disp_t", None) != tt:
            self._disp_val = case.leader_displacements(tt)
            self._disp_t = tt
        return self._disp_val


def prescribed(case) -> np.ndarray:
    """(n_regions, 2) bool: which components each leader region prescribes
    ("xy" both; a roller grip "x" or "y" one)."""
    return np.array([r.components for r in case.leaders], dtype=bool).reshape(-1, 2)


def _kernels():
    from . import kernels

    return kernels


def _disp(model: PBDModel, positions: np.ndarray) -> np.ndarray:
    """Displacements as a (2, N) array."""
    return np.ascontiguousarray((np.asarray(positions, dtype=np.float64) - model.reference).T)


def step(model: PBDModel, state: State, backend: str = "auto") -> State:
    """The state after one Jacobi step from `state` (a new object; `state`
    is left untouched)."""
    eng = Engine(model, state.broken, backend)
    u = _disp(model, state.positions)
    out = np.empty_like(u)
    eng.advance(u, out, state.t + 1)
    return State(state.t + 1, model.reference + out.T, eng.broken.copy())


class NumericalError(ValueError):
    """The state became non-finite; `partial` holds the trajectory saved
    up to the last finite step (or None)."""

    def __init__(self, message: str, partial: "Trajectory | None" = None):
        super().__init__(message)
        self.partial = partial


#: A displacement larger than this times (body size + largest leader
#: displacement) is a blow-up: the rules average neighbours, so a sane run
#: stays within the leaders' reach by orders of magnitude.
DIVERGENCE_FACTOR = 1e3


def divergence_bound(model: PBDModel) -> float:
    """The displacement beyond which a run counts as blown up."""
    size = float(np.ptp(model.reference, axis=0).max()) if model.n_sites else 1.0
    return DIVERGENCE_FACTOR * (size + model.case.max_leader_displacement())


def _check_finite(model: PBDModel, u: np.ndarray, t: int, bound: float = math.inf) -> None:
    # the largest |u| without a temporary |u| array; NaN propagates through both
    hi, lo = float(u.max(initial=0.0)), float(u.min(initial=0.0))
    m = max(hi, -lo) if hi == hi and lo == lo else math.nan
    if not m <= bound:
        rule = model.case.rule
        hint = f"a smaller rule.K than {rule.K!r}" if rules.lookup(rule).lateral else "smaller leader displacements"
        what = "became non-finite" if not math.isfinite(m) else f"diverged (a displacement of {m:.3g}, beyond {bound:.3g})"
        raise NumericalError(f"positions {what} at step {t} (rule {rule.name!r}); accepted: {hint}")


def run(
    model: PBDModel,
    steps: int | None = None,
    every: int | None = 1,
    tol: float | None = None,
    progress: bool | None = None,
    save_steps=False,
    state: State | None = None,
    backend: str = "auto",
    pe1: bool = True,
) -> Trajectory:
    """Run the case's Jacobi steps and keep a trajectory.

    Parameters
    ----------
    steps : number of steps (default ``case.steps``)
    every : save every `every`-th step (step 0 and the last step always);
        None saves only those two
    tol : stop once max PE2 < tol after the leaders stopped (default
        ``case.relax_tol``; None runs all steps)
    progress : tqdm bar; None shows one if the run looks longer than ~3 s
    save_steps : True adds the case's ``saved_steps``; an iterable adds those
    state : start from this state (default the reference)
    backend : 'auto' (default: 'numba' from `auto_kernel_min_sites` sites on),
        'numba' (fused kernels where they cover the case) or 'scipy'
    pe1 : False leaves the trajectory's PE1 NaN (not computed at the saved
        steps, for a caller that reads only positions); PE2 and the
        stopping test are the same
    """
    case = model.case
    steps = case.steps if steps is None else steps
    if isinstance(steps, bool) or not isinstance(steps, (int, np.integer)) or steps < 0:
        raise ValueError(f"steps must be an integer >= 0, got {steps!r}")
    if every is not None and (isinstance(every, bool) or not isinstance(every, (int, np.integer)) or every < 1):
        raise ValueError(f"every must be an integer >= 1 or None, got {every!r}")
    tol = case.relax_tol if tol is None else tol
    if tol is not None and not (tol > 0 and math.isfinite(tol)):
        raise ValueError(f"tol must be a positive number, got {tol!r}")
    extra = set()
    if save_steps is True:
        extra = set(case.saved_steps)
    elif save_steps:
        extra = {int(s) for s in save_steps}
    if state is None:
        # from the reference configuration (no copy of it held during the run)
        t0 = 0
        eng = Engine(model, None, backend)
        u = np.zeros((2, model.n_sites))
    else:
        t0 = state.t
        eng = Engine(model, state.broken, backend)
        u = _disp(model, state.positions)
    state = None
    rec = _Saved(model.n_sites, _saved_bound(t0, t0 + steps, every, extra))

    def record(t, uu, prev=None):
        """Save step t (displacements `uu`; `prev` those at t-1 for PE2, None: zero)."""
        i = rec.row()
        x = rec.positions[i]
        np.add(model.reference, uu.T, out=x)
        rec.steps[i] = t
        if not pe1:
            rec.pe1[i] = np.nan
        elif eng.kernel is None:
            rec.pe1[i] = _pe1(model, x, eng.broken)
        else:
            _kernels().positions_pe1(model, x, eng.broken, out=rec.pe1[i])
        if prev is None:
            rec.pe2[i] = 0.0
        elif eng.kernel is None:
            rec.pe2[i] = _pe2(prev.T, uu.T)
        else:
            _kernels().displacement_pe2(prev, uu, out=rec.pe2[i])
        # (the pair ids are computed on first use: not where no bond breaks)
        rec.broken[i] = int(np.unique(model.neighbours.pair[eng.broken]).size) if eng.broken.any() else 0

    record(t0, u)
    start = time.perf_counter()
    schedule = _Schedule(first=t0, last=t0 + steps, every=every, extra=frozenset(extra), tol=tol, progress=progress)

    def trajectory(state: State | None, seconds: float, converged: bool = False) -> Trajectory:
        rec.trim()
        if state is None:
            # the final state: the last saved step (its positions are the
            # trajectory's last row, not a copy)
            # (and the engine's broken flags, as its break steps below, not
            # copies: the engine ends with the run)
            state = State(int(rec.steps[-1]), rec.positions[-1], eng.broken)
        return Trajectory(
            steps=rec.steps,
            positions=rec.positions,
            pe1=rec.pe1,
            pe2=rec.pe2,
            broken=rec.broken,
            seconds=seconds,
            state=state,
            converged=converged,
            break_step=eng.break_step,
        )

    try:
        t, u, converged = _relax(model, eng, u, schedule, record)
    except (NumericalError, KeyboardInterrupt) as err:
        # Ctrl-C, like a blow-up, keeps the steps saved so far on the exception
        last_saved = State(int(rec.steps[rec.n - 1]), rec.positions[rec.n - 1].copy(), eng.broken.copy())
        err.partial = trajectory(last_saved, time.perf_counter() - start)
        raise
    seconds = time.perf_counter() - start
    if rec.steps[rec.n - 1] != t:
        record(t, u)
    u = None  # the trajectory's arrays come without the displacements
    return trajectory(None, seconds, converged)


@dataclass(frozen=True)
class _Schedule:
    """What `run` asks of its stepping loop: the steps it takes
    (`first` + 1 .. `last`), the ones it saves (every `every`-th, those in
    `extra`, and `last`), when it stops early (max PE2 < `tol` once the
    leaders have stopped) and whether it shows a progress bar (None: if the
    run looks longer than ~3 s)."""

    first: int
    last: int
    every: int | None
    extra: frozenset
    tol: float | None
    progress: bool | None

    def saves(self, t: int) -> bool:
        return (self.every is not None and t % self.every == 0) or t in self.extra or t == self.last


def _saved_bound(t0: int, last: int, every: int | None, extra: set) -> int:
    """How many steps a run from t0 to last can save: step t0, the
    multiples of `every`, the `extra` steps, the last and a stop step."""
    n = 3 + (last // every - t0 // every if every is not None else 0)
    return n + sum(1 for s in extra if t0 < s <= last and (every is None or s % every))


class _Saved:
    """The saved steps of a run, written in place into arrays allocated for
    `bound` steps at most (no list of per-step arrays stacked at the end,
    which held every saved step twice). Capacity grows by a sixteenth (at
    least a row) up to the bound and is trimmed at the end, with
    ``ndarray.resize``: a realloc, which for large arrays remaps pages
    rather than copying them."""

    def __init__(self, n_sites: int, bound: int):
        self.bound = bound
        self.n = 0
        cap = min(bound, 2)
        self.steps = np.empty(cap, dtype=np.int64)
        self.positions = np.empty((cap, n_sites, 2))
        self.pe1 = np.empty((cap, n_sites))
        self.pe2 = np.empty((cap, n_sites))
        self.broken = np.empty(cap, dtype=np.int64)

    def _resize(self, cap: int) -> None:
        for name in ("steps", "positions", "pe1", "pe2", "broken"):
            a = getattr(self, name)
            a.resize((cap,) + a.shape[1:], refcheck=False)

    def row(self) -> int:
        """The index of the next saved step (capacity grown as needed)."""
        if self.n == len(self.steps):
            n = len(self.steps)
            self._resize(min(self.bound, n + max(1, n // 16)))
        self.n += 1
        return self.n - 1

    def trim(self) -> None:
        if self.n != len(self.steps):
            self._resize(self.n)


def _relax(model: PBDModel, eng: Engine, u: np.ndarray, schedule: _Schedule, record) -> tuple[int, np.ndarray, bool]:
    """The stepping loop of `run`, from displacements `u` (2, N) at step
    ``schedule.first``; `record(t, u, u_prev)` keeps a saved step. Returns
    (last step, its u, converged). The loop's state is t, u and the scratch
    arrays made here; `u` may be overwritten."""
    case = model.case
    t0, last, tol, progress = schedule.first, schedule.last, schedule.tol, schedule.progress
    t = t0
    out = np.empty_like(u)
    # the scipy path's stopping measure needs a work array; the kernels do not
    diff = np.empty_like(u) if eng.kernel is None and tol is not None else None
    steps = last - t0
    loading = case.loading_steps
    check_every_step = rules.lookup(case.rule).lateral
    bar = None
    converged = False
    bound = divergence_bound(model)
    start = time.perf_counter()
    while t < last:
        t += 1
        eng.advance(u, out, t)
        if check_every_step:
            _check_finite(model, out, t, bound)
        want = schedule.saves(t)
        stop = False
        if tol is not None and t > loading and eng.kernel is not None:
            stop = _kernels().displacement_max_pe2(u, out) < tol
        elif tol is not None and t > loading:
            np.subtract(out, u, out=diff)
            np.square(diff, out=diff)
            stop = bool(np.sqrt((diff[0] + diff[1]).max(initial=0.0)) < tol)
        if want or stop:
            _check_finite(model, out, t, bound)
            record(t, out, u)
        u, out = out, u
        if stop:
            converged = True
            break
        if bar is None and progress is not False:
            el = time.perf_counter() - start
            if progress or ((t - t0 >= 50 or el > 1.0) and el / (t - t0) * steps > 3.0):
                from tqdm.auto import tqdm

                bar = tqdm(total=steps, initial=t - t0, desc=case.name, unit="step", leave=False)
        elif bar is not None:
            bar.update(1)
    if bar is not None:
        bar.close()
    _check_finite(model, u, t, bound)
    return t, u, converged


#: Above this many followers `equilibrium` ('auto') switches from SuperLU
#: to algebraic multigrid: LU's fill grows faster than n (measured n^1.4),
#: the multigrid's work as n. The multigrid solve is ahead from ~5 000
#: followers (square body, x and y: 0.019 vs 0.031 s; 20 000: 0.066 vs
#: 0.144 s; 60 000: 0.24 vs 0.58 s; load 4), but it loads numba (0.4-0.6 s
#: once per process), which the bodies below this limit do not repay.
LU_LIMIT = 60_000


def _refuse_inexact(model: PBDModel) -> None:
    """ValueError unless the case's relaxed state has an exact fixed point
    (`rules.has_exact_equilibrium`)."""
    case = model.case
    spec = rules.lookup(case.rule)
    if not spec.linear:
        lin = ", ".join(repr(n) for n in rules.names() if rules.lookup(n).linear)
        raise ValueError(
            f"equilibrium needs a linear rule; got {spec.name!r}; accepted: {lin} "
            "(relax with run(..., tol=...) instead)"
        )
    if case.fracture is not None:
        raise ValueError(
            "equilibrium needs a case without fracture (bonds break along the path); "
            "accepted: fracture = None (relax with run(..., tol=...) instead)"
        )


def fixed_point_system(model: PBDModel):
    """The linear system of the relaxed state with the frame eliminated.

    Returns ``(W_eff, c, leaders)``: body displacements satisfy
    ``u = W_eff @ u + c`` at every follower (then the Poisson coupling),
    ``W_eff = W_body + W_frame @ F`` (n_body, n_body).
    """
    case = model.case
    _refuse_inexact(model)
    if rules.lookup(case.rule).weights == "stiffness":
        raise ValueError("internal: the elastic rule's fixed point is its stiffness system (see equilibrium)")
    W, c = rules.operator(model, case.rule.name, case.rule.anchored)
    nb = model.n_body
    Wb = W[:, :nb]
    if model.n_frame:
        Wb = Wb + W[:, nb:] @ model.frame_matrix
    return Wb.tocsr(), c


def equilibrium(
    model: PBDModel,
    leader_displacements=None,
    method: str = "auto",
    rtol: float = 1e-12,
) -> np.ndarray:
    """The relaxed positions (N, 2): the fixed point of the Jacobi step.

    Parameters
    ----------
    leader_displacements : (n_regions, 2), default the case's displacement
        at its last step; the leaders are the regions still leading then.
        (L, n_regions, 2): L load levels of the same leaders, solved
        together on one system (one factorisation or hierarchy; the
        multigrid starts each from the levels already solved), returned
        as (L, N, 2)
    method : 'lu' (sparse direct), 'amg' (multigrid: aggregation AMG and
        CG where the vote-scaled system is symmetric, Ruge-Stueben and
        BiCGSTAB where it is not; see `_amg_solver`), 'iterative'
        (ILU-preconditioned BiCGSTAB) or 'auto' (LU up to `LU_LIMIT`
        followers, AMG above)
    rtol : relative residual of the iterative solves
    """
    methods = ("auto", "lu", "amg", "iterative")
    if method not in methods:
        raise ValueError(f"unknown method {method!r}; accepted: {', '.join(methods)}")
    case = model.case
    if rules.lookup(case.rule).weights == "stiffness" and rules.elastic_model(case.rule).finite_strain:
        return elastic_neohookean.equilibrium(model, leader_displacements)
    if rules.lookup(case.rule).weights == "stiffness":
        _refuse_inexact(model)
        return _elastic_equilibrium(model, leader_displacements, method, rtol)
    _refuse_inexact(model)
    W, c = rules.operator(model, case.rule.name, case.rule.anchored)
    disp, lead = _leader_data(model, leader_displacements)
    levels = disp.ndim == 3
    D = disp if levels else disp[None]
    nb, L = model.n_body, len(D)
    lid = np.flatnonzero(lead)
    # fixed[j, c]: component c of site j is prescribed (a leader's, unless
    # its region is a roller grip free in c); the others are unknowns
    fixed = np.zeros((nb, 2), dtype=bool)
    fixed[lid] = prescribed(case)[model.leader_region[lid]]
    ub = np.zeros((L, nb, 2))
    for i in range(L):
        ub[i][fixed] = D[i][model.leader_region[:nb]][fixed]
    if method == "auto":
        method = "lu" if int((~fixed).any(axis=1).sum()) <= LU_LIMIT else "amg"
    lateral = rules.lookup(case.rule).lateral
    # row scale that makes the system a graph Laplacian (symmetric) where the
    # neighbourhoods are symmetric: the number of votes of each row
    deg = np.diff(model.neighbours.indptr)[:nb].astype(float)
    F = model.frame_matrix if model.n_frame else sp.csr_matrix((0, nb))

    def votes(uc):
        """W_eff uc for body displacements uc (nb, k) of one component (the
        frame following its body sites)."""
        return W @ np.concatenate([uc, F @ uc]) if model.n_frame else W @ uc

    unknown = [np.flatnonzero(~fixed[:, comp]) for comp in (0, 1)]
    same = len(unknown[0]) == len(unknown[1]) and np.array_equal(unknown[0], unknown[1])
    solvers = {}
    # one block per follower set: x and y together (and every level) where
    # they share it and y does not read the solved x (the Poisson coupling)
    groups = [(0, 1)] if same and not lateral else [(0,), (1,)]
    for group in groups:
        fol = unknown[group[0]]
        if not len(fol):
            continue
        key = fol.tobytes()
        if key not in solvers:
            solvers[key] = _fixed_point_solver(method, W, F, deg, fol, rtol)
        cols = []
        for comp in group:
            b = votes(ub[:, :, comp].T) + c[:, comp : comp + 1]
            if comp == 1 and lateral:
                # The lateral coupling reads the rule's x output (W_eff u + c)_x,
                # which equals u_x at every site whose x is not prescribed: a
                # known source once u_x is solved.
                bx = votes(ub[:, :, 0].T) + c[:, :1]
                b = b + case.poisson_K * model.da[:, None] * bx
            cols.append(deg[fol, None] * b[fol])
        x = solvers[key](np.concatenate(cols, axis=1))
        for g, comp in enumerate(group):
            ub[:, fol, comp] = x[:, g * L : (g + 1) * L].T
    if not levels:
        return _positions_from_body(model, ub[0])
    x = np.empty((L, model.n_sites, 2))
    for i in range(L):
        x[i] = _positions_from_body(model, ub[i])
    return x


def _fixed_point_solver(method, W, F, deg, fol, rtol):
    """The solve function (B (n, k) -> X (n, k)) of the scaled fixed-point
    system diag(deg) (I - W_eff) at the unknowns `fol` under `method`."""
    if method == "amg":
        from . import multigrid

        S = multigrid.fixed_point_rows(W, F, deg, fol)
        return _amg_solver(S, rtol, multigrid.is_symmetric(S, SYMMETRY_TOL))
    nb = W.shape[0]
    Weff = W[:, :nb] + W[:, nb:] @ F if F.shape[0] else W
    S = (sp.diags(deg) @ (sp.identity(nb, format="csr") - Weff)).tocsr()[fol][:, fol].tocsc()
    return _solver(method, S, rtol)


def _positions_from_body(model, ub):
    """All sites' positions (N, 2) from the body displacements (n_body, 2):
    the frame follows its assigned body sites."""
    nb = model.n_body
    u = np.zeros((model.n_sites, 2))
    u[:nb] = ub
    if model.n_frame:
        u[nb:] = model.frame_matrix @ ub
    x = model.reference + u
    if not np.isfinite(x).all():
        raise ValueError("equilibrium is not finite: some followers are not connected to any leader")
    return x

def _leader_data(model, leader_displacements):
    case = model.case
    last = case.steps
    if leader_displacements is None:
        leader_displacements = case.leader_displacements(last)
    disp = np.asarray(leader_displacements, dtype=float)
    if disp.shape[-2:] != (model.n_regions, 2) or disp.ndim not in (2, 3) or not disp.size:
        raise ValueError(
            f"leader_displacements must have shape ({model.n_regions}, 2) or (L, {model.n_regions}, 2), got {disp.shape}"
        )
    return disp, model.leaders_at(last)


def _elastic_equilibrium(model, leader_displacements, method, rtol):
    """The elastic rule's fixed point: K_ff u_f = -K_fp u_p over the
    components that are not prescribed (followers both, roller grips one),
    the P1 FEM solution on the rule's triangulation."""
    disp, lead = _leader_data(model, leader_displacements)
    if disp.ndim == 3:
        return np.stack([_elastic_equilibrium(model, d, method, rtol) for d in disp])
    nb = model.n_body
    stiff = rules.elastic_stiffness(model)
    lid = np.flatnonzero(lead)
    fixed = np.zeros((nb, 2), dtype=bool)
    fixed[lid] = prescribed(model.case)[model.leader_region[lid]]
    ub = np.zeros((nb, 2))
    ub[fixed] = disp[model.leader_region[:nb]][fixed]
    fs = fixed.T.ravel()  # stacked [x; y] layout
    free, pre = np.flatnonzero(~fs), np.flatnonzero(fs)
    if len(free):
        if method == "auto":
            method = "pardiso" if _pardiso().pardiso_available() else "lu" if len(free) <= ELASTIC_LU_LIMIT else "amg"
        from . import elastic

        if method == "pardiso" and nb >= elastic.ASSEMBLY_MIN_SITES:
            # K_ff's upper triangle and -K_fp u_p straight from the blocks
            from . import elastic_assembly

            U, rhs, _ = elastic_assembly.condensed_upper(stiff, fs, ub.T.ravel())
        else:
            K = stiff.matrix()
            A = K[free][:, free].tocsc()
            rhs = -(K[free][:, pre] @ ub.T.ravel()[pre])
            U = _pardiso().upper_triangle(A.tocsr()) if method == "pardiso" else None
        if method == "pardiso":
            solve = _elastic_cholesky(U)
        elif method == "lu":
            # K_ff is SPD: a symmetric ordering fills about a third less than COLAMD
            solve = _lu_solver(A, permc_spec="MMD_AT_PLUS_A", options=dict(SymmetricMode=True))
        elif method == "amg":
            # smoothed aggregation with the rigid-body modes, CG (K_ff is SPD)
            p = np.tile(model.reference[:nb], (2, 1))[free]
            comp = (free >= nb).astype(int)
            B = np.zeros((len(free), 3))
            B[comp == 0, 0] = 1.0
            B[comp == 1, 1] = 1.0
            B[:, 2] = np.where(comp == 0, -p[:, 1], p[:, 0])
            solve = _elastic_amg_solver(A, rtol, B)
        else:
            solve = _solver(method, A, rtol)
        st = ub.T.ravel()
        st[free] = solve(rhs)
        ub = st.reshape(2, nb).T.copy()
    return _positions_from_body(model, ub)


def _pardiso():
    from .. import pardiso

    return pardiso


def _elastic_cholesky(U):
    """MKL PARDISO's Cholesky of the SPD elastic system (`pardiso`; the
    default where MKL loads). Measured, square lattice, one process, load
    3-4: 2e5 sites (4e5 unknowns) 28 s with SuperLU, 2.8-3.5 s with PARDISO. A
    system whose Cholesky meets a non-positive pivot, or whose solution
    leaves a residual (a follower connected to no leader), goes to SuperLU,
    which solves it or says it is singular. `U`: the system's upper
    triangle (CSR, columns sorted)."""
    pd = _pardiso()

    def lu():
        A = (U + sp.triu(U, k=1).T).tocsc()
        return _lu_solver(A, permc_spec="MMD_AT_PLUS_A", options=dict(SymmetricMode=True))

    try:
        chol = pd.Pardiso(pd.upper_triangle(U))
    except pd.NotPositiveDefinite:
        return lu()

    def solve(b):
        x = chol.solve(b)
        r = U @ x + U.T @ x - U.diagonal() * x - b
        if np.all(np.isfinite(x)) and np.linalg.norm(r) <= 1e-8 * np.linalg.norm(b):
            return x
        return lu()(b)

    return solve


def _solver(method, A, rtol):
    """The solve function of `method` ('lu' or 'iterative') for A."""
    if method == "lu":
        return _lu_solver(A)
    return _iterative_solver(A, rtol)


def _lu_solver(A, **kw):
    try:
        lu = spla.splu(A, **kw)
    except RuntimeError as err:
        raise ValueError(
            f"the fixed-point system is singular ({err}): some followers are not connected "
            "to any leader; accepted: a body whose every part touches a leader region"
        ) from None
    return lu.solve


#: The elastic rule's equilibrium uses sparse LU up to this many unknowns
#: (2 per follower), smoothed-aggregation AMG above: on the loaded 2-core
#: machine LU took 4.8 s on 80 000 unknowns, SA-AMG 18 s, Ruge-Stueben 57 s.
ELASTIC_LU_LIMIT = 2_000_000


def _elastic_amg_solver(A, rtol, B):
    """Smoothed-aggregation AMG (near-nullspace B: the rigid-body modes) as
    a CG preconditioner, for the SPD elastic system."""
    import pyamg

    ml = pyamg.smoothed_aggregation_solver(A.tocsr(), B=B, symmetry="symmetric")

    def solve(b):
        if not np.any(b):
            return np.zeros_like(b)
        x = ml.solve(b, tol=rtol, accel="cg", maxiter=500)
        if not np.linalg.norm(b - A @ x) <= 10 * rtol * np.linalg.norm(b):
            raise ValueError("the elastic equilibrium did not converge under AMG; accepted: method='lu'")
        return x

    return solve


#: A scaled system counts as symmetric when |S - S^T| is below this times max |S|.
SYMMETRY_TOL = 1e-14


def _amg_solver(S, rtol, symmetric):
    """Multigrid for the scaled fixed-point system S (rows of I - W at the
    followers times each row's number of votes: an M-matrix, weakly
    diagonally dominant). Returns solve(B) for B (n,) or (n, k).

    `symmetric` S (the graph Laplacian of the lattice with the leaders
    eliminated: symmetric neighbourhoods, no frame site shared by two body
    sites that do not both see it) is solved by flexible conjugate
    gradients preconditioned by `multigrid.AggregationAMG` (pairwise
    aggregation, K-cycle), two right-hand sides per pass over the matrix.
    Each right-hand side starts from the Galerkin projection on the
    solutions already found with this solver and on the constant (exact for
    a common leader translation, and for any load level that combines levels
    already solved: a program's levels are multiples of one another); a
    column whose start meets the tolerance is not iterated.
    benchmarks/bench_equilibrium.py measures it beside the same call on
    the package at commit 5302562 (this multigrid before its unsigned
    indices, fused dots and buffers) and beside the solver before that (CG
    preconditioned by pyamg's Ruge-Stueben V-cycle, one right-hand side at
    a time, the system sliced and scaled through scipy), alternated in one
    process: on the square body, x and y, min of 3 rounds at load 3.8-3.9
    on 2 cores, 1e5 / 1e6 / 4e6 sites 0.11 / 1.53 / 6.00 s (n^1.11, CPU
    time n^1.09; rtol 1e-10: 0.10 / 1.26 / 5.00 s) against 0.18 / 2.84 /
    15.09 s at 5302562 (paired medians new / 5302562 0.60 / 0.53 / 0.40)
    and 0.36 / 5.42 / 27.1 s for Ruge-Stueben; at load 1.2-1.5, 1e6 sites
    1.37 s against 2.22 s (0.62); 20 iterations at every size. What made
    the difference (paired, alternated, at 1e6 unless said): index arrays
    read as unsigned views in every kernel (numba then drops the
    negative-index wraparound: the finest level's forward and backward
    sweeps 6.7 + 12.8 ms against 10.9 + 18.3 ms; the system build 42 against
    70 ms, the hierarchy 0.13-0.15 against 0.19 s), the K-cycle's and FCG's
    dots accumulated in the backward sweep and the cycle's buffers
    allocated once (set-up and solve 0.68-0.70x), FCG's direction and update
    in one pass (0.94x), a level of one off-diagonal value swept without
    reading it (0.94x at 4e6; 2.5 % on the code before), the start checked
    by FCG itself and the basis grown only when used (~0.1 s at 1e6).
    Lost: the matrix values in float32 where that is exact (cycle 0.96x but
    the solve 1.01x at 1e6, 1.03x at 4e6: the conversions cost what the
    bytes saved), the K-cycle's combination and second right-hand side
    folded into the sweeps (cycle 1.18x slower), red-black ordering (sweeps
    no faster, 60 iterations with the aggregates of the permuted matrix), a
    symmetry check scanning one row per entry instead of two (no faster);
    a coarse-grid start was not built: the residual falls 0.71 -> 0.10 ->
    0.014 in the first two iterations, then by 0.25-0.27 per iteration, so
    a start that costs about one iteration saves at most two. Earlier, on
    the 1e6-site square: a K-cycle on every level (1.3x slower: its
    coarse visits double per level), on none (a V-cycle with the optimal
    coarse step: 35 iterations, 2.3x), a K-cycle on the even levels (20
    iterations at rtol 1e-10 against 15), the hierarchy in float32 (no
    faster), Notay's skip of the second inner iteration (no faster), the
    matrix read four times per iteration (the sweeps, the residual
    and CG's product apart: the fused kernels are 1.44x faster), pyamg's own
    pairwise aggregation (104 iterations), smoothed aggregation without
    prolongation smoothing (W-cycle, 53), Ruge-Stueben with direct
    interpolation (setup 1.0 s, solve 2x) and MKL PARDISO's sparse Cholesky
    (one thread, factorisation and both solves: 0.65 / 4.85 s at 1e5 / 1e6
    sites against the multigrid's hierarchy and solve, 0.14 / 1.60 s, same
    run); two threads on the finest level's CG vector kernels (within the
    noise); earlier still, on Ruge-Stueben: smoothed aggregation in four
    settings and other Ruge-Stueben settings (symmetric strength theta 0.5,
    Jacobi, PMIS) slower. The tolerance: the positions land within ~5 rtol
    of the largest leader displacement (1e6 sites: 2.3e-14 from the
    5302562 solution, 3.4e-11 from Ruge-Stueben's; rtol 1e-10 lands 8.8e-10
    away; catalogue cases at most 8.4e-12 and 9.9e-10 from LU); rtol 1e-10
    saves 4 of 20 iterations, but sits on the catalogue test's 1e-9 bound,
    so the default stays 1e-12.

    Otherwise: pyamg's Ruge-Stueben hierarchy of S accelerated by BiCGSTAB,
    GMRES if BiCGSTAB stalls, one column at a time."""
    n = S.shape[0]
    ones = np.ones(n)
    if symmetric:
        from . import multigrid

        try:
            ml = multigrid.AggregationAMG(S)
        except RuntimeError as err:  # the coarsest level is singular
            raise ValueError(
                f"the fixed-point system is singular ({err}): some followers are not connected "
                "to any leader; accepted: a body whose every part touches a leader region"
            ) from None
        # an S-orthonormal basis of the constant and of the solutions found
        # so far (V, and SV = S V): the start of each right-hand side is its
        # Galerkin projection V V^T b (orthonormal: two solutions of nearly
        # one direction made the Gram matrix singular to rounding)
        # A solution joins the basis when the next start needs it (a call
        # of one level never pays for it: at 1e6 sites two S products and
        # the Gram-Schmidt passes, ~0.1 s).
        cap = 12
        # stored as rows (VT = V^T): numpy's products with slices of an
        # F-ordered (n, cap) array took 10x longer at 1e6 sites
        VT, SVT = np.empty((cap, n)), np.empty((cap, n))
        q = [0]
        pending = []

        def basis():
            while pending:
                keep(pending.pop(0))
            return q[0]

        def keep(x):
            j = q[0]
            if j >= cap:
                return
            Sx = S @ x
            size = float(x @ Sx)
            if j:
                for _ in range(2):  # classical Gram-Schmidt, twice
                    x = x - VT[:j].T @ (SVT[:j] @ x)
                Sx = S @ x
            e = float(x @ Sx)
            if not e > 1e-16 * size:  # in the span already
                return
            VT[j], SVT[j] = x / np.sqrt(e), Sx / np.sqrt(e)
            q[0] += 1

        keep(ones)

        def converged(res):
            if not (res <= rtol).all():
                raise ValueError(
                    "the fixed-point system did not converge under AMG (some followers may not be "
                    "connected to any leader); accepted: method='lu'"
                )

        def solve(b):
            B = np.asarray(b, dtype=float).reshape(n, -1)
            m = B.shape[1]
            if m <= 2:
                # x and y of one level together (one pass over the matrix for
                # both); FCG leaves a column whose start meets rtol as it is
                k = basis()
                x, its, res = ml.solve(B, x0=VT[:k].T @ (VT[:k] @ B), rtol=rtol, maxiter=200)
                converged(res)
                pending.extend(x[:, j].copy() for j in range(m) if np.any(x[:, j]))
                return x.reshape(np.shape(b))
            # more columns (load levels): every column left starts from its
            # projection on the basis (the residual from S V, no product with
            # S; `multigrid._project`); those it solves are done, and of the
            # others one is solved and joins the basis (a program's levels are
            # multiples of one another: after the first, most are)
            X = np.empty_like(B)
            todo = np.arange(m)
            while len(todo):
                k = basis()
                ok, coef = multigrid._project(B, todo, VT, SVT, k, rtol, X)
                if ok.all():
                    break
                j = int(np.flatnonzero(~ok)[0])
                x, its, res = ml.solve(B[:, todo[j]], x0=coef[j] @ VT[:k], rtol=rtol, maxiter=200)
                converged(res)
                X[:, todo[j]] = x
                if np.any(x):
                    pending.append(x)
                todo = np.delete(todo[~ok], 0)
            return X.reshape(np.shape(b))

        solve.symmetric = True
        solve.hierarchy = ml
        return solve

    import pyamg

    ml = pyamg.ruge_stuben_solver(S.tocsr())
    a1 = S @ ones

    def solve1(b):
        if not np.any(b):
            return np.zeros_like(b)
        # the constant that best explains b (exact for a rigid translation)
        x0 = ones * (float(a1 @ b) / float(a1 @ a1)) if np.any(a1) else None
        nb = np.linalg.norm(b)
        x = ml.solve(b, x0=x0, tol=rtol, accel="bicgstab", maxiter=200)
        if not np.linalg.norm(b - S @ x) <= 10 * rtol * nb:
            x, info = spla.gmres(S, b, x0=x, rtol=rtol, atol=0.0, M=ml.aspreconditioner(), restart=50, maxiter=20)
            if info != 0 or not np.linalg.norm(b - S @ x) <= 10 * rtol * nb:
                raise ValueError(
                    "the fixed-point system did not converge under AMG (some followers may not be "
                    "connected to any leader); accepted: method='lu'"
                )
        return x

    solve = _columnwise(solve1)
    solve.symmetric = False
    return solve


def _columnwise(solve1):
    """solve(B) for B (n,) or (n, k) from a one-column solve."""

    def solve(b):
        b = np.asarray(b, dtype=float)
        if b.ndim == 1:
            return solve1(b)
        return np.stack([solve1(np.ascontiguousarray(b[:, q])) for q in range(b.shape[1])], axis=1)

    return solve


def _iterative_solver(A, rtol):
    try:
        ilu = spla.spilu(A, drop_tol=1e-3, fill_factor=5)
    except RuntimeError as err:
        raise ValueError(f"the fixed-point system is singular ({err})") from None
    M = spla.LinearOperator(A.shape, ilu.solve)

    def solve(b):
        if not np.any(b):
            return np.zeros_like(b)
        x, info = spla.bicgstab(A, b, rtol=rtol, atol=0.0, M=M, maxiter=5000)
        if info != 0:
            x, info = spla.gmres(A, b, x0=x, rtol=rtol, atol=0.0, M=M, restart=100, maxiter=200)
        if info != 0:
            raise ValueError(f"iterative equilibrium solve did not converge (info {info})")
        return x

    return _columnwise(solve)
