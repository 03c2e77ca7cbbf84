"""The Jacobi time step: the rule's operator, built once, and one step,
which maps the caller's state (displacements, `state.Bonds`) to the next.

`relaxation.run` steps a case; `fixed_point.equilibrium` solves its relaxed
state (both re-exported by the package).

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

import numpy as np
import scipy.sparse as sp

from . import elastic, elastic_neohookean, fast, fracture, rules
from .fast import KERNEL_MIN_SITES, auto_kernel_min_sites  # noqa: F401  (read from here)
from .fixed_point import fixed_point_system  # noqa: F401  (read from here by the comparisons)
from .model import PBDModel, prescribed  # noqa: F401  (prescribed: read from here by the comparisons)
from .state import Bonds, State, Trajectory, initial_state  # noqa: F401  (read from here too)


def _matvec(W: sp.csr_matrix, x: np.ndarray, out: np.ndarray) -> None:
    """out += W @ x, one coordinate at a time (SciPy's public product: its
    private in-place kernel measured no faster, paired, astm_square at a
    and a/4: public / private medians 0.98 and 1.08 at load 9.6-9.8, the
    same bits)."""
    out += W @ x


#: Step backends: 'auto' (the default: the fused kernels from
#: `auto_kernel_min_sites` sites on, scipy below), 'numba' (the fused kernels
#: of `fast.kernels` wherever they cover the case), or 'scipy' (the sparse
#: products: the reference, and the path of any case the kernels do not
#: cover). Without numba, or with PBD_VS_FEM_FAST=0, every backend is
#: 'scipy' (`fast.available`).
BACKENDS = ("auto", "numba", "scipy")


class Engine:
    """Stepping machinery of one model: the operator's layout and the
    fracture thresholds, fixed for the model, the operator's values for the
    broken set last stepped, and work buffers. `advance` is the whole step;
    `step` and `run` use it. The evolving state (displacements, `Bonds`)
    is the caller's, passed to each step.

    Displacements are held as (2, N) arrays (x row, y row), so that each
    coordinate is one contiguous vector for the sparse product.

    `backend` 'numba' steps with the fused kernels of `pbd.fast.kernels` where
    they cover the case (`kernel` is then set), else with scipy; 'scipy'
    always uses the sparse products; 'auto' (default) is 'numba' from
    `auto_kernel_min_sites` sites on and 'scipy' below. `broken` (nnz,)
    bool: the bonds broken where the engine's runs start (default none); it
    chooses the path (the kernels take bonds broken in reverse pairs only)
    and the operator is first filled for it.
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
        start = np.zeros(nbh.nnz, bool) if broken is None else np.array(broken, dtype=bool)
        self.distance = self.fracture.distance if self.fracture is not None else "euclidean"
        self.fictitious = self.fracture.fictitious if self.fracture is not None else "neutral"
        self.dynamic = not self.spec.linear
        self.source = None
        # (n_regions, 2): the components each leader region prescribes; a
        # roller grip's other component is the rule's, as at a follower
        self.cmask = prescribed(case)
        # the elastic rule: one stacked (2 n_body, 2 N) operator, refilled for each broken set
        self.stiff = rules.elastic_stiffness(model) if self.spec.weights == "stiffness" else None
        # the elastic rule on a finite-strain energy: its own nonlinear follower step
        finite = self.stiff is not None and rules.elastic_model(case.rule).finite_strain
        self.finite = elastic_neohookean.Stepper(model) if finite else None
        if not fast.available() or finite:
            backend = "scipy"
        elif backend == "auto":
            backend = "numba" if model.n_sites >= auto_kernel_min_sites(case) else "scipy"
        self.kernel = None
        if backend == "numba" and self.stiff is None and self.cmask.all():
            steps = np.where(start, 0, -1).astype(np.int32) if self.fracture is not None else None
            self.kernel = fast.load_kernels().stepper(model, start, steps)
        # the elastic rule's fused step around its operator (pbd/fast/kernels.py),
        # rebuilt with the operator
        self._elastic_kernel = (self.kernel is None and backend == "numba" and self.stiff is not None
                                and self.fracture is None and self.cmask.all())
        self._follower_ops: dict[int, tuple] = {}  # `_follower_rows`, per leader set
        if self.kernel is None:
            self._scipy_operator()
        self.F = model.frame_matrix.tocsr()
        # frame sites shared by several body sites leave a crack's gap
        self._frame_split = self.fracture is not None and fracture.has_shared_frame(model)
        # pure caches, each a function of its key: the leaders' indices per
        # set of leading regions, their masks, the elastic rule's roller
        # components (`_follow_rollers`), the leaders' displacement of the
        # last step asked (`_displacement`)
        self._leaders_cache: dict[tuple, tuple] = {}
        self._lead_masks: dict[tuple, np.ndarray] = {}
        self._roller_t: dict[tuple, np.ndarray | None] = {}
        self._disp_t, self._disp_val = None, None
        self._rownorm = None  # 1 / row sums when the data holds raw weights (this step's)
        # the distance weights' bond difference operator and work arrays
        # (the unbroken distance-weighted rule on the scipy path)
        self._diff = self._difference_operator() if self.kernel is None and self.dynamic and self.fracture is None else None
        # the operator's values are those of one broken set: `start`'s now
        # (`_adopt` refills them for the bonds a step is given)
        self._bonds, self._held = None, start
        self._fill(start)

    # ------------------------------------------------------ the operator ---
    def _scipy_operator(self):
        """The scipy path's operator layout and buffers (the kernels need
        none of it); `_fill` writes its values."""
        model = self.model
        self.lay = rules.layout(model, self.fracture is not None)
        if self.fracture is not None:
            self.threshold = fracture.thresholds(model)
            self.bond_test = fracture.BondTest(model.neighbours, self.threshold, self.distance)
        data = np.empty(len(self.lay.indices))
        self.W = sp.csr_matrix((data, self.lay.indices, self.lay.indptr), shape=self.lay.shape, copy=False)
        # scipy may copy on construction; keep a handle on the live data array
        self.data = self.W.data
        if self.stiff is not None:
            self._sbuf = np.empty(2 * self.nb)
            # the roller components the elastic operator is filled for
            self._rollers = self._roller_sites(0)

    def _fill(self, broken: np.ndarray) -> None:
        """The operator's values that depend on which bonds are broken, for
        the broken set `broken` (the distance weights are the step's own,
        `_refresh_weights`)."""
        if self.kernel is None or self._elastic_kernel:
            if self.stiff is not None:
                self._refill_elastic(broken)
            elif not self.dynamic:
                self._refill(None, broken)
                self._follower_ops.clear()  # they hold rows of the values replaced
        if self._elastic_kernel:
            self.kernel = fast.load_kernels().ElasticStepper(self.model, self.A, self.source)
        if self._frame_split:
            self._set_frame(fracture.frame_operator(self.model, broken) if broken.any() else self.model.frame_matrix.tocsr())

    def _adopt(self, bonds: Bonds) -> None:
        """Make the operator that of `bonds`' broken set. Cached: the values
        are a function of the broken set, named here by the `Bonds` object
        (only the steps it is given to write it, and they refill the values
        as they break bonds); a new object is compared with the set the
        values were filled for, and refilled only where it differs."""
        if bonds is self._bonds:
            return
        if self.kernel is not None and not self._elastic_kernel:
            self._bind_kernel(bonds)
        if not np.array_equal(bonds.broken, self._held):
            self._fill(bonds.broken)
        self._bonds, self._held = bonds, bonds.broken

    def _bind_kernel(self, bonds: Bonds) -> None:
        """Point the fused kernels at `bonds` (their stepper holds its own
        handles on the arrays it reads and writes, `fast.kernels.stepper`)."""
        broken = bonds.broken
        if self.fracture is None:
            takes = not broken.any()
        else:
            p = self.nbh.partner
            has = p >= 0
            takes = bonds.break_step is not None and np.array_equal(broken[has], broken[p[has]])
        if not takes:
            raise ValueError(
                "the fused kernels step bonds broken in reverse pairs only (none without fracture), with "
                "their break steps; accepted: Engine(model, broken) for these bonds, or backend='scipy'"
            )
        st = self.kernel.__self__
        st.broken = broken
        if self.fracture is not None:
            st.break_step = bonds.break_step

    def _distance_weights(self, u, broken):
        """Distance weights for the unbroken distance-weighted rule, written
        unnormalised straight into the operator's data; the row sums are
        divided out of the product instead (an n-vector, not an nnz one).
        The bond vectors come from one sparse difference operator."""
        nbh = self.nbh
        gx, gy = self._gx, self._gy
        gx[:] = self._ex
        _matvec(self._diff, u[0], gx)
        gy[:] = self._ey
        _matvec(self._diff, u[1], gy)
        np.hypot(gx, gy, out=self.data)
        rs = np.add.reduceat(self.data, nbh.indptr[:-1])
        if not (rs > 0).all():
            self._rownorm = None
            self._refill(u, broken)
            return
        self._rownorm = 1.0 / rs
        if not self.anchored:
            src = np.empty((2, self.nb))
            src[0] = np.add.reduceat(self.data * self._ex, nbh.indptr[:-1]) * self._rownorm
            src[1] = np.add.reduceat(self.data * self._ey, nbh.indptr[:-1]) * self._rownorm
            self.source = src
        else:
            self.source = None

    def _difference_operator(self) -> sp.csr_matrix:
        """The bond difference operator (nnz, N) of the distance weights,
        u_k - u_j per bond, with its work arrays and the bond vectors by
        component."""
        nbh = self.nbh
        nnz = nbh.nnz
        cols = np.empty(2 * nnz, dtype=nbh.indices.dtype)
        cols[0::2], cols[1::2] = nbh.indices, nbh.rows
        data = np.tile([1.0, -1.0], nnz)
        ptr = np.arange(0, 2 * nnz + 1, 2, dtype=nbh.indices.dtype)
        self._gx = np.empty(nnz)
        self._gy = np.empty(nnz)
        self._ex = np.ascontiguousarray(nbh.vector[:, 0])
        self._ey = np.ascontiguousarray(nbh.vector[:, 1])
        return sp.csr_matrix((data, cols, ptr), shape=(nnz, self.model.n_sites))

    def _refill_elastic(self, broken):
        st = self.stiff
        eb = elastic.broken_edges(st, self.nbh, broken) if broken.any() else None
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

    def _refill(self, u_int, broken):
        raw = rules.raw_weights(self.rule, self.nbh, None if u_int is None else u_int.T, broken, self.s)
        src = rules.fill(
            self.nbh, self.lay, raw, self.anchored, self.data,
            broken if self.fracture is not None else None, self.s, self.fictitious,
        )
        self.source = None if src is None else np.ascontiguousarray(src.T)

    # -------------------------------------------------------- the leaders ---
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

    # ------------------------------------------------------------ the step ---
    def advance(self, u: np.ndarray, out: np.ndarray, t: int, bonds: Bonds, disp: np.ndarray | None = None) -> int:
        """One step into step `t`: read displacements `u` (2, N) and the
        bonds `bonds` at t-1, write `out` (2, N) at t and the bonds the
        step breaks into `bonds` (in place: broken, break step t).

        `u` serves as the intermediate configuration and is restored before
        return; `disp` (n_regions, 2) overrides the leaders' displacement.
        Returns the number of bonds broken at this step.
        """
        self._adopt(bonds)
        lidx, lreg, runs = self.leaders(t)
        if disp is None:
            disp = self._displacement(t)
        values = disp if runs is not None else disp[lreg].T
        saved = [(u[0, a:b].copy(), u[1, a:b].copy()) for a, b, _ in runs] if runs is not None else u[:, lidx].copy()
        try:
            # 1. the intermediate configuration
            self._set_leaders(u, runs, lidx, values)
            if self.kernel is not None:
                newly = self._fused_step(u, out, t, lidx, bonds)
            else:
                self._follow_rollers(t, bonds.broken)
                newly = self._break_bonds(u, t, bonds)
                self._refresh_weights(u, bonds.broken)
                # 2. all followers at once: out = W u_int + c (or the finite-strain balance)
                if self.finite is not None:
                    self.finite(u, out, t)
                else:
                    self._followers(u, out, lidx, lreg)
                self._set_leaders(out, runs, lidx, values)
                # 3. the frame follows its assigned body sites
                self._frame(out)
        finally:  # also on Ctrl-C inside the step: `u` is then still the state at t-1
            self._restore(u, runs, lidx, saved)
        return newly

    def _fused_step(self, u, out, t, lidx, bonds) -> int:
        """Steps 2 and 3 in one pass of the compiled kernel (pbd/fast/),
        which breaks bonds in `bonds` and writes their break steps."""
        newly = self.kernel(u, out, self._lead_mask(t, lidx), t)
        if newly:
            self._fill(bonds.broken)  # the operator follows the new broken set
            if self._frame_split:
                # the frame of this step follows the sides still bonded
                self._frame(out)
        return newly

    def _follow_rollers(self, t: int, broken: np.ndarray) -> None:
        """The elastic rule with roller grips: the operator of the
        components prescribed at step t (refilled when they change)."""
        if self.stiff is None or self.cmask.all():
            return
        key = self.leaders_key(t)
        if key not in self._roller_t:
            self._roller_t[key] = self._roller_sites(t)
        r = self._roller_t[key]
        if (r is None) != (self._rollers is None) or (r is not None and not np.array_equal(r, self._rollers)):
            self._rollers = r
            self._refill_elastic(broken)

    def _break_bonds(self, u: np.ndarray, t: int, bonds: Bonds) -> int:
        """Fracture: the bonds of the intermediate configuration `u` past
        their shell's threshold break (for good, both ends, in `bonds`) and
        the operator follows; returns how many broke."""
        if self.fracture is None:
            return 0
        hit = self.bond_test(u.T, bonds.broken)
        if not hit.any():
            return 0
        bonds.broken[hit] = True
        bonds.break_step[hit] = t
        self._fill(bonds.broken)
        return int(hit.sum())

    def _refresh_weights(self, u: np.ndarray, broken: np.ndarray) -> None:
        """Distance weights read the intermediate configuration."""
        if not self.dynamic:
            return
        if self.fracture is None:
            self._distance_weights(u, broken)
        else:
            self._refill(u, broken)

    def _followers(self, u: np.ndarray, out: np.ndarray, lidx: np.ndarray, lreg: np.ndarray) -> None:
        """Step 2: the body's new displacements out[:, :n_body] = W u + c
        (then the Poisson rule's lateral coupling)."""
        nb = self.nb
        if self.stiff is not None:
            buf = self._sbuf
            if self.source is None:
                buf.fill(0.0)
            else:
                buf[:] = self.source
            _matvec(self.A, u.reshape(-1), buf)
            out[0, :nb] = buf[:nb]
            out[1, :nb] = buf[nb:]
        else:
            W = self.W if self.dynamic or self.fracture is not None else self._follower_rows(lidx, lreg)
            for c in (0, 1):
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

    def _frame(self, out: np.ndarray) -> None:
        """Step 3: every frame site takes the mean displacement of its
        assigned body sites."""
        if not self.F.shape[0]:
            return
        for c in (0, 1):
            of = out[c, self.nb:]
            of.fill(0.0)
            _matvec(self.F, out[c, : self.nb], of)

    def _follower_rows(self, lidx: np.ndarray, lreg: np.ndarray) -> sp.csr_matrix:
        """`W` without the rows of the sites leading now in both components
        (cached per set of leaders, emptied when W's values are refilled;
        for an operator that does not change along a run): the step
        overwrites those rows with the leaders' programs, so their products
        were thrown away (2 449 of astm_square's 6 701 rows). The other rows
        are W's own, so the step's result is the same, bit for bit."""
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
        key = self.leaders_key(t)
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
        """The leaders' programs at step t; after the last move it is
        constant (one entry cached: a function of the step it is keyed on)."""
        case = self.model.case
        tt = min(t, case.loading_steps + 1) if all(r.program.table is None for r in case.leaders) else t
        if self._disp_t != tt:
            self._disp_val = case.leader_displacements(tt)
            self._disp_t = tt
        return self._disp_val


def _disp(model: PBDModel, positions: np.ndarray) -> np.ndarray:
    """Displacements as a (2, N) array."""
    return np.ascontiguousarray((np.asarray(positions, dtype=np.float64) - model.reference).T)


def step(model: PBDModel, state: State, backend: str = "auto") -> State:
    """The state after one Jacobi step from `state` (a new object; `state`
    is left untouched)."""
    eng = Engine(model, state.broken, backend)
    bonds = Bonds.of(model, state)
    u = _disp(model, state.positions)
    out = np.empty_like(u)
    eng.advance(u, out, state.t + 1, bonds)
    return State(state.t + 1, model.reference + out.T, bonds.broken, bonds.break_step)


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
