"""Chebyshev semi-iteration of the relaxation, and how far a state is from
its fixed point.

Once the leaders have stopped, the Jacobi step is a fixed affine map
x -> M x + c of the free components (followers both, a roller grip's free
one); its error e = x - x* shrinks by at most rho = max |eig(M)| a step.
Near 1 - 1e-5 (the elastic rule on astm_square) that is millions of steps.
The Chebyshev semi-iteration (Golub and Varga 1961; for position-based
dynamics Wang 2015) combines the plain step x_hat with the site's own
position two steps back,

    x(k+1) = omega(k+1) * (x_hat(k+1) - x(k-1)) + x(k-1),
    omega(1) = 1, omega(2) = 2 / (2 - rho^2), omega(k+1) = 4 / (4 - rho^2 omega(k)),

so each site still reads only its neighbours and its own past, plus one
global scalar per step; the error after k steps is T_k(M / rho) / T_k(1 / rho)
e(0), about 2 r^k with r = rho / (1 + sqrt(1 - rho^2)): steps ~ 1/sqrt(1 - rho)
instead of 1/(1 - rho). The step is first centred on its spectrum
[lo, hi] (`Spectrum.gamma`, Wang's under-relaxation gamma): x_hat = gamma
(M x + c) + (1 - gamma) x has the same fixed point and its spectrum is
[-rho_c, rho_c], rho_c = (hi - lo) / (2 - lo - hi) <= rho.

It runs only once the leaders have stopped (and every leader region that
is released has been): before, the map changes every step, and the loading
transient, its propagation delay of one layer a step and the lag the
comparison measures at each saved step, is the paper's Jacobi run, kept
bit for bit. `Relaxation.delay` holds it back further.

The spectrum is that of the followers' step operator the rules build as a
sparse matrix (`rules.RuleKind.stacked_operator`, frame columns folded onto
the body sites they follow): the top of it by shift-invert Arnoldi about
+1 (one sparse LU factorisation, like the one `equilibrium` makes), the
bottom by plain Arnoldi, taken a margin low (`Spectrum.lo_bound`). It is
computed once, when the run starts, logged, and reported with the run
(`Relaxer.report`). A rule whose weights depend on the configuration
(`distance_weighted`) is estimated on its reference weights, and a case
with fracture on its unbroken operator: there rho is an estimate, not a
bound.

Stopping: `distance` is the RMS over the followers of |u - u*|, over the
pull, where the fixed point u* is computed; `residual_bound` bounds it from
the plain step's increment, ||M e|| <= rho ||e|| <= rho ||x_hat - x|| / (1 - hi)
(exact in the RMS norm for a symmetric M: the elastic rule's step is
symmetric in the P-weighted norm, the vote rules' in the degree-weighted
one, so in the RMS norm the bound holds up to those weights' spread).
A residual alone (or max PE2) does not bound the distance: at rho = 1 - 4.5e-6
it is 2.2e5 times smaller than the distance.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from . import rules
from .model import FOLLOWER, PBDModel

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Spectrum:
    """The extreme real eigenvalues of the followers' step operator M.

    Attributes
    ----------
    lo, hi : the smallest real part among M's eigenvalues (to
        `BOTTOM_TOL`) and the largest
    imag : the largest imaginary part found at those ends (0 for the
        symmetric-like operators; the semi-iteration assumes a real spectrum)
    n_free : the number of free components (the operator's size)
    """

    lo: float
    hi: float
    imag: float = 0.0
    n_free: int = 0

    @property
    def rho(self) -> float:
        """The Jacobi step's spectral radius."""
        return max(abs(self.lo), abs(self.hi))

    @property
    def lo_bound(self) -> float:
        """`lo` less `BOTTOM_MARGIN`: the low end the centring takes (an
        estimate above the true one would let the modes below it grow)."""
        return self.lo - BOTTOM_MARGIN * (1.0 + abs(self.lo))

    @property
    def gamma(self) -> float:
        """The relaxation factor that centres [lo_bound, hi] on 0."""
        return 2.0 / (2.0 - self.lo_bound - self.hi)

    @property
    def rho_centred(self) -> float:
        """The spectral radius of the centred step gamma M + (1 - gamma) I."""
        return (self.hi - self.lo_bound) / (2.0 - self.lo_bound - self.hi)

    def steps_to(self, reduction: float, accelerated: bool) -> float:
        """Steps that reduce the slowest mode's bound by `reduction` (e.g.
        1e-3): of the plain step, or of the semi-iteration (`accelerated`)."""
        if not accelerated:
            return math.log(reduction) / math.log(self.rho)
        rc = self.rho_centred
        r = rc / (1.0 + math.sqrt(1.0 - rc * rc))
        return math.log(reduction / 2.0) / math.log(r)

    def describe(self) -> str:
        return (f"rho {self.rho:.10f} (1 - {1.0 - self.rho:.3g}; spectrum [{self.lo:.6g}, {self.hi:.10f}], "
                f"{self.n_free} free components), centred gamma {self.gamma:.6g} rho_c {self.rho_centred:.10f}")


def free_components(model: PBDModel, step: int) -> np.ndarray:
    """(2 n_body,) bool in the stacked layout [x of body sites; y of body
    sites]: the components no leader prescribes at `step`."""
    case = model.case
    nb = model.n_body
    comps = np.array([r.components for r in case.leaders], dtype=bool).reshape(-1, 2)
    fixed = np.zeros((nb, 2), dtype=bool)
    lid = np.flatnonzero(model.leaders_at(step))
    fixed[lid] = comps[model.leader_region[lid]]
    return ~fixed.T.ravel()


def follower_operator(model: PBDModel, step: int) -> sp.csr_matrix:
    """The step's linear part on the free components at `step` (leaders
    held, frame folded onto the body sites it follows): the error of a
    relaxation maps as e -> M e. For a rule without a fixed operator, its
    operator at the reference configuration."""
    case = model.case
    kind = rules.lookup(case.rule)
    if kind.linear:
        A, _ = kind.stacked_operator(model)
    else:
        # the weights at the reference configuration (u = 0), one W per component
        W, _ = rules.operator(model, case.rule.name, case.rule.anchored, u=np.zeros((model.n_sites, 2)))
        A = sp.block_diag([W, W], format="csr")
    nb, N = model.n_body, model.n_sites
    if model.n_frame:
        # stacked body displacements -> stacked displacements of all sites
        one = sp.vstack([sp.identity(nb, format="csr"), model.frame_matrix]).tocsr()
        A = (A @ sp.block_diag([one, one], format="csr")).tocsr()
    else:
        A = A[:, np.r_[0:nb, N : N + nb]]
    free = np.flatnonzero(free_components(model, step))
    return A[free][:, free].tocsr()


def _start(n: int) -> np.ndarray:
    """Arnoldi's start vector: random (seeded), since a symmetric one (all
    ones) stays in the subspace of the specimen's symmetric modes and misses
    the others (on a strip the lowest eigenvalue is a mode alternating
    across the rows)."""
    return np.random.default_rng(0).standard_normal(n)


def _top(M: sp.csr_matrix, tol: float) -> complex:
    """The eigenvalue of M nearest 1: shift-invert Arnoldi about 1, whose
    eigenvalue 1 / (lambda - 1) is well separated where lambda clusters
    at 1 (plain Arnoldi would need ~1 / sqrt(1 - rho) iterations)."""
    return _nearest(M, 1.0, tol)


#: Arnoldi's tolerance and restarts for the low end, and the margin taken
#: below it (in units of 1 + |estimate|): the low end only centres the
#: step, and an estimate above the true one is what must not happen (the
#: modes below it would grow), so it is taken a little low. Where Arnoldi
#: does not converge the low end is -1 less the margin (a convergent
#: step's eigenvalues lie in the unit disc).
BOTTOM_TOL = 1e-3
BOTTOM_MAXITER = 100
BOTTOM_MARGIN = 2e-3


def _nearest(M: sp.csr_matrix, sigma: float, tol: float) -> complex:
    """The eigenvalue of M nearest `sigma` (shift-invert Arnoldi)."""
    n = M.shape[0]
    lu = spla.splu((M - sigma * sp.identity(n, format="csc")).tocsc())
    op = spla.LinearOperator((n, n), matvec=lu.solve, dtype=float)
    mu = spla.eigs(op, k=1, which="LM", tol=tol, v0=_start(n), maxiter=5000, return_eigenvectors=False)
    return complex(sigma + 1.0 / mu[0])


def _bottom(M: sp.csr_matrix) -> complex:
    """M's smallest real eigenvalue by plain Arnoldi to `BOTTOM_TOL` (its
    Ritz value lies within that, relatively, of an eigenvalue; `Spectrum`
    centres on it less `BOTTOM_MARGIN`). (Shift-invert below the low
    end converges slowly where it clusters, as at -1 on the square
    lattice: 13 s against 0.7 s at 27 576 sites.)"""
    n = M.shape[0]
    try:
        low = spla.eigs(M, k=1, which="SR", tol=BOTTOM_TOL, v0=_start(n), maxiter=BOTTOM_MAXITER,
                        return_eigenvectors=False)[0]
    except spla.ArpackNoConvergence:
        log.info("the low end of the spectrum did not converge; taking -1")
        low = complex(-1.0)
    return low


def mutual_bonds(model: PBDModel) -> bool:
    """Whether every bond between body sites is held by both ends (the
    lattice's own symmetric neighbourhoods; not k = 5). Then the vote
    rules' steps are symmetric in the degree-weighted norm and their
    spectra real, as the semi-iteration needs."""
    nbh, nb = model.neighbours, model.n_body
    rows, cols = np.asarray(nbh.rows), np.asarray(nbh.indices)
    body = (rows < nb) & (cols < nb)
    A = sp.csr_matrix((np.ones(int(body.sum())), (rows[body], cols[body])), shape=(nb, nb))
    return (A != A.T).nnz == 0


def spectrum(M: sp.spmatrix, tol: float = 1e-12) -> Spectrum:
    """The extreme eigenvalues of the step operator `M` (for a convergent
    step they lie in the unit disc): its largest real part to `tol`
    (shift-invert Arnoldi), a lower bound of its smallest (`_bottom`)."""
    n = M.shape[0]
    if n == 0:
        return Spectrum(0.0, 0.0, 0.0, 0)
    if n <= 3:
        ev = np.linalg.eigvals(M.toarray())
        hi, lo = ev[np.argmax(ev.real)], ev[np.argmin(ev.real)]
    else:
        hi, lo = _top(M.tocsr(), tol), _bottom(M.tocsr())
    return Spectrum(float(lo.real), float(hi.real), float(max(abs(lo.imag), abs(hi.imag))), n)


def relaxation_spectrum(model: PBDModel, step: int) -> Spectrum:
    """`spectrum` of `follower_operator(model, step)`, logged."""
    s = spectrum(follower_operator(model, step))
    log.info("%s: relaxation spectrum %s", model.case.name, s.describe())
    return s


# -------------------------------------------------------------- schedule ---
def omegas(rho: float, n: int) -> np.ndarray:
    """omega(1..n) of the semi-iteration for spectral radius `rho`, by its
    recurrence: omega(1) = 1, omega(2) = 2 / (2 - rho^2),
    omega(k+1) = 4 / (4 - rho^2 omega(k))."""
    if not 0.0 <= rho < 1.0:
        raise ValueError(f"rho must be in [0, 1) for a convergent step, got {rho!r}")
    out = np.empty(n)
    for k in range(n):
        out[k] = 1.0 if k == 0 else 2.0 / (2.0 - rho * rho) if k == 1 else 4.0 / (4.0 - rho * rho * out[k - 1])
    return out


def omega_closed_form(rho: float, k: np.ndarray) -> np.ndarray:
    """omega(k+1) = 2 T_k(1/rho) / (rho T_{k+1}(1/rho)) for k >= 1 (and
    omega(1) = 1), T the Chebyshev polynomials; with r = rho / (1 +
    sqrt(1 - rho^2)): (2 r / rho) (1 + r^(2k)) / (1 + r^(2k+2))."""
    k = np.asarray(k)
    r = rho / (1.0 + math.sqrt(1.0 - rho * rho))
    j = k - 1
    w = (2.0 * r / rho) * (1.0 + r ** (2 * j)) / (1.0 + r ** (2 * j + 2)) if rho > 0 else np.ones(k.shape)
    return np.where(k == 1, 1.0, w)


class SemiIteration:
    """The semi-iteration's state: the positions two steps back and the
    step count. `combine` turns a plain step into the accelerated one, in
    place; it starts at step `start` (the first step of relaxation plus
    the delay) and leaves earlier steps as they are."""

    def __init__(self, spec: Spectrum, start: int):
        self.spec = spec
        self.start = int(start)
        self.gamma = spec.gamma
        self.rho = spec.rho_centred
        self.k = 0
        self.omega = 1.0
        self.prev = None

    def combine(self, t: int, u: np.ndarray, out: np.ndarray) -> None:
        """`out` (the plain step from `u`, both (2, N)) becomes x(k+1)."""
        if t < self.start:
            return
        if self.gamma != 1.0:
            out *= self.gamma
            out += (1.0 - self.gamma) * u
        self.k += 1
        if self.k == 1:
            self.omega = 1.0
        else:
            r2 = self.rho * self.rho
            self.omega = 2.0 / (2.0 - r2) if self.k == 2 else 4.0 / (4.0 - r2 * self.omega)
            out -= self.prev
            out *= self.omega
            out += self.prev
        if self.prev is None:
            self.prev = u.copy()
        else:
            self.prev[...] = u


# -------------------------------------------------------------- stopping ---
def followers(model: PBDModel) -> np.ndarray:
    """Indices of the follower sites (the sites the distance is taken over)."""
    return np.flatnonzero(np.asarray(model.kind) == FOLLOWER)


def distance(u: np.ndarray, u_star: np.ndarray, fol: np.ndarray, pull: float) -> float:
    """RMS over the followers `fol` of |u - u*|, over `pull`; `u`, `u_star`
    (2, N) displacements."""
    if not len(fol):
        return 0.0
    d = u[:, fol] - u_star[:, fol]
    return float(np.sqrt(np.einsum("ij,ij->", d, d) / len(fol))) / pull


def residual_bound(u: np.ndarray, x_hat: np.ndarray, free: np.ndarray, spec: Spectrum, n_followers: int,
                   pull: float) -> float:
    """The bound on `distance` of the plain step `x_hat` from `u` (both
    (2, N)): rho ||x_hat - u|| / (1 - hi) over the free components, as an
    RMS over the followers, over `pull`. `free` (2 n_body,) as
    `free_components` (the stacked body components)."""
    nb = len(free) // 2
    d = (x_hat[:, :nb] - u[:, :nb]).ravel()[free]
    gap = 1.0 - spec.hi
    if not gap > 0:
        return math.inf
    return spec.rho * float(np.sqrt(d @ d)) / gap / math.sqrt(max(n_followers, 1)) / pull


# ------------------------------------------------------------- the run ---
def last_change(case) -> int:
    """The last step at which the step operator changes: the leaders' last
    move or a leader region's release, whichever comes later."""
    rel = [r.release_step for r in case.leaders if r.release_step is not None]
    return max([case.loading_steps, *rel])


@dataclass(frozen=True)
class Method:
    """A relaxation method: its name (`Relaxation.method`), one line, and
    whether it needs the step's spectrum."""

    name: str
    summary: str
    accelerated: bool


#: The relaxation methods, one per name in `case.RELAXATION_METHODS`.
METHODS = {
    m.name: m
    for m in (
        Method("jacobi", "the paper's Jacobi steps, repeated", False),
        Method("chebyshev", "Chebyshev semi-iteration of the Jacobi step once the leaders stop", True),
    )
}

#: The stopping measures, by what they read.
MEASURES = {
    "distance": "RMS distance to the computed fixed point over the followers, over the pull",
    "bound": "bound on that distance from the step's increment and the spectral gap, rho |dx| / (1 - lambda_max)",
    "max_pe2": "max PE2 below relax_tol: a residual, which does not bound the distance to the fixed point",
    "none": "no stopping measure: the run takes its step count",
}


class Relaxer:
    """What a run does around its steps once the leaders stop: the
    method's combination (`after_step`) and the stopping measure, and what
    it reports (`report`).

    `fixed_point` () -> (N, 2) positions: the computed fixed point where the
    case has one (None: the bound is the measure). The measure is taken
    where the case asks for a method other than Jacobi or a tolerance;
    otherwise the run is the paper's and nothing is added to it (its stop,
    if any, is the engine's max-PE2 test at `pe2_tol`).
    """

    def __init__(self, model: PBDModel, first: int, last: int, fixed_point=None, pe2_tol: float | None = None):
        case = model.case
        rel = case.relaxation
        self.model = model
        self.method = METHODS[rel.method]
        self.tol = rel.tol
        self.delay = rel.delay
        self.settle = last_change(case)
        self.start = max(self.settle + 1 + rel.delay, first + 1)
        wanted = self.method.accelerated or self.tol is not None
        self.measure = "distance" if wanted and fixed_point is not None else "bound" if wanted else (
            "none" if pe2_tol is None else "max_pe2")
        self.pe2_tol = pe2_tol
        self.spec = None
        self.semi = None
        self._fixed_point = fixed_point
        self._u_star = None
        self._buf = None
        self.value = math.nan
        self.stopped = False
        if self.measure in ("none", "max_pe2"):
            return
        self.fol = followers(model)
        self.pull = float(case.max_leader_displacement()) or 1.0
        if self.method.accelerated and not mutual_bonds(model):
            raise ValueError(
                f"relaxation.method = 'chebyshev' needs a real spectrum, so bonds held by both ends; case "
                f"{case.name!r} (k = {case.k}) has one-sided bonds; accepted: method = 'jacobi', or a "
                "neighbourhood of the lattice's own shells")
        if last <= self.settle:
            return  # no step of this run comes after the leaders stop
        if self.method.accelerated or self.measure == "bound":
            self.spec = relaxation_spectrum(model, self.settle + 1)
            self.free = free_components(model, self.settle + 1)
        if self.method.accelerated:
            if not (self.spec.lo > -1.0 - 2 * BOTTOM_TOL and self.spec.hi < 1):
                raise ValueError(
                    f"relaxation.method = 'chebyshev' needs a step that contracts; case {case.name!r} has "
                    f"eigenvalues in [{self.spec.lo:.6g}, {self.spec.hi:.6g}]; accepted: method = 'jacobi'")
            self.semi = SemiIteration(self.spec, self.start)

    @property
    def u_star(self) -> np.ndarray:
        """The fixed point's displacements (2, N), computed on first use."""
        if self._u_star is None:
            self._u_star = np.ascontiguousarray((np.asarray(self._fixed_point()) - self.model.reference).T)
        return self._u_star

    def _measure(self, u: np.ndarray, x_hat: np.ndarray) -> float:
        if self.measure == "distance":
            return self._distance(x_hat)
        return residual_bound(u, x_hat, self.free, self.spec, len(self.fol), self.pull)

    def _distance(self, u: np.ndarray) -> float:
        """`distance` of `u` on contiguous body slices into a buffer (the
        followers are body sites; a weight of 1 at each): every step, at the
        cost of about one PE2 (fancy indexing cost twice a step)."""
        if self._buf is None:
            nb = self.model.n_body
            self._buf = np.empty((2, nb))
            self._weight = np.zeros(nb)
            self._weight[self.fol] = 1.0
        nb = len(self._weight)
        buf = self._buf
        np.subtract(u[:, :nb], self.u_star[:, :nb], out=buf)
        np.multiply(buf, buf, out=buf)
        if not len(self.fol):
            return 0.0
        return math.sqrt(float(buf[0] @ self._weight + buf[1] @ self._weight) / len(self.fol)) / self.pull

    def after_step(self, t: int, u: np.ndarray, out: np.ndarray) -> bool:
        """After the plain step `out` from `u` (both (2, N)) into step `t`:
        True where the measure meets the tolerance (`out` is then the final
        state, the plain step); else `out` becomes the method's iterate."""
        if self.measure in ("none", "max_pe2") or t <= self.settle:
            return False
        if self.tol is not None:
            self.value = self._measure(u, out)
            if self.value < self.tol:
                self.stopped = True
                return True
        if self.semi is not None:
            self.semi.combine(t, u, out)
        return False

    def report(self, t: int, u: np.ndarray, u_prev: np.ndarray | None = None, converged: bool = False) -> dict:
        """The run's relaxation as plain values (pbd.npz, the summary): the
        method, the spectrum where estimated, the measure, its tolerance and
        its value at the last step `t` (displacements `u`, `u_prev` the step
        before, for the bound: there the value is that of the last plain
        step, an estimate after an accelerated one; `converged` whether the
        run stopped on a tolerance)."""
        if self.measure == "max_pe2":
            self.stopped = converged
        out = {"method": self.method.name, "delay": self.delay, "start": self.start, "measure": self.measure,
               "measure_means": MEASURES[self.measure],
               "tol": self.pe2_tol if self.measure == "max_pe2" else self.tol, "stopped": self.stopped, "step": int(t)}
        if self.spec is not None:
            out.update(rho=self.spec.rho, lambda_min=self.spec.lo, lambda_max=self.spec.hi,
                       gamma=self.spec.gamma, rho_centred=self.spec.rho_centred, n_free=self.spec.n_free,
                       spectrum_of=("the step operator" if rules.lookup(self.model.case.rule).linear
                                    and self.model.case.fracture is None else
                                    "the step operator at the reference configuration, unbroken (an estimate)"))
        if self.measure == "distance" and t > self.settle:
            self.value = distance(u, self.u_star, self.fol, self.pull)
        elif self.measure == "bound" and self.spec is not None and not self.stopped and u_prev is not None:
            self.value = residual_bound(u_prev, u, self.free, self.spec, len(self.fol), self.pull)
        out["value"] = None if not math.isfinite(self.value) else float(self.value)
        return out


def describe(report: dict) -> str:
    """One line for a run's summary from its `Relaxer.report`."""
    line = f"relaxation {report['method']}"
    if "rho" in report:
        line += f" (rho = 1 - {1.0 - report['rho']:.3g}, centred {report['rho_centred']:.8f}, from step {report['start']})"
    if report["measure"] == "none":
        return line + "; stopping: none, fixed step count"
    if report["measure"] == "max_pe2":
        return line + (f"; stopping: max PE2 < {report['tol']:g} ({'met' if report['stopped'] else 'not met'}; "
                       "a residual, no bound on the distance to the fixed point)")
    val = report["value"]
    line += f"; {report['measure']} to the fixed point {'n/a' if val is None else f'{val:.3g}'} of the pull"
    if report["tol"] is not None:
        line += f" ({'met' if report['stopped'] else 'not met'}: tol {report['tol']:g})"
    return line
