"""Lattice refinement: does a rule's equilibrium converge to elasticity?

The same shape and leader regions are meshed by finer and finer lattices
(spacing a / f for f = 1, 2, 4); each level's exact PBD equilibrium is
compared with one FEM reference (linear, the rule's ν, a fine P2 mesh,
solved once per shape: the FEM problem does not see the lattice). The
error is the RMS of |u_pbd - u_fem| over the followers, normalised by the
largest leader displacement; the order is the slope of log error against
log a (least squares). The `elastic` rule is the P1 finite element on the
lattice's triangulation, so its error falls with a; the paper's rules
converge to a different continuum and level off.

The held square (`held_refinement`) is the manufactured case: every
boundary site a leader of its own, placed by one smooth finite-strain map
(`bent_and_sheared`), against FEM with the same map on the whole boundary
of the same square. No free edge, no clamp corner: the field is as smooth
as the map, and the elastic rule (linear or neo-Hookean) converges at
O(a²), where the clamped strip's corners hold it below.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ...case import Case, FEMSettings, Lattice, LeaderRegion, Program, Rule
from ...casefile import load_case
from ...catalogue import get_case
from ...fem.held_boundary import solve_held
from ...figures import figure, legend_outside, save as save_figure
from ...geometry import ASTMD638, Box, Rectangle
from ..measures import engines
from ..measures.fields import follower_field
from ..measures.fit import fit_nu
from ..measures.metrics import rms_distance
from .compare import compare_case

#: Refinement factors of the lattice spacing.
LEVELS = (1, 2, 4)
#: The FEM reference: P2 on a mesh this fine (in units of the coarsest spacing).
REFERENCE_ORDER = 2


def refined(case: Case, factor: float) -> Case:
    """`case` on its lattice with every spacing divided by `factor`."""
    lat = case.lattice
    new = Lattice(lat.kind, lat.a / factor, None if lat.b is None else lat.b / factor, lat.angle)
    return dataclasses.replace(case, lattice=new, name=f"{case.name}_a{lat.a / factor:g}")


def clamped_rectangle(width: float = 8.0, height: float = 4.0, band: float = 0.5,
                      lattice: Lattice = Lattice("square"), rule: Rule = Rule("elastic")) -> Case:
    """A rectangle clamped over a band of width `band` at each end, the
    right band pulled by 0.4 in x (FEM at ν = 0.3). The band is wider than half the
    coarsest row offset, so every lattice level clamps the same area as FEM."""
    return Case(
        name="clamped_rectangle", description=f"Clamped rectangle {width:g} x {height:g}, pulled 0.4.",
        shape=Rectangle(width, height), lattice=lattice, rule=rule, steps=1,
        leaders=(
            LeaderRegion("left", Box(xmax=band)),
            LeaderRegion("right", Box(xmin=width - band), Program(velocity=(0.4, 0.0), ramp_steps=1)),
        ),
        fem=FEMSettings(nu=0.3),
    )


@dataclass(frozen=True)
class Level:
    """One refinement level: lattice, rule, spacing a, sites, error."""

    lattice: str
    rule: str
    a: float
    n_sites: int
    error_rms: float


def fit_order(a, err) -> float:
    """Slope of log(err) against log(a) (least squares)."""
    a, err = np.asarray(a, float), np.asarray(err, float)
    return float(np.polyfit(np.log(a), np.log(err), 1)[0])


class Reference:
    """The FEM reference of one shape and leader set at one ν: assembled
    and factorised once, evaluated at any lattice's followers."""

    def __init__(self, case: Case, h: float):
        self.case = case
        self.solver = engines.fem_linear_solver(case, nu=case.fem.nu, order=REFERENCE_ORDER, h=h, plane="stress")
        self.d = case.leader_displacements(case.steps)
        self.solution = self.solver.solve(self.d)
        self.scale = case.max_leader_displacement()

    def error(self, points, u) -> float:
        return rms_distance(u, self.solution.displacement_at(points), self.scale)


def pbd_field(case: Case):
    """The followers' field at the exact equilibrium of `case`."""
    P = engines.pbd()
    model = P.build_model(case)
    x = np.asarray(P.equilibrium(model), dtype=float)
    return model, follower_field(np.asarray(model.reference), x, np.asarray(model.kind))


def study(case: Case, lattices, rules, *, h: float | None = None) -> list[Level]:
    """Refine `case` over `lattices` x `rules` x `LEVELS` against one FEM
    reference (`Reference`, at the case's FEM ν; h defaults to half the
    finest level's spacing)."""
    a0 = min(lat.a for lat in lattices)
    h = 0.5 * a0 / max(LEVELS) if h is None else h
    ref = Reference(case, h)
    out = []
    for lat in lattices:
        for rule in rules:
            for f in LEVELS:
                c = refined(dataclasses.replace(case, lattice=lat, rule=rule), f)
                model, sites = pbd_field(c)
                out.append(Level(lat.kind, rule.name, c.lattice.a, model.n_body, ref.error(sites.points, sites.u)))
    return out


def orders(levels: list[Level]) -> dict[tuple[str, str], float]:
    """The fitted order of each (lattice, rule)."""
    keys = sorted({(lv.lattice, lv.rule) for lv in levels})
    res = {}
    for k in keys:
        sel = [lv for lv in levels if (lv.lattice, lv.rule) == k]
        res[k] = fit_order([lv.a for lv in sel], [lv.error_rms for lv in sel])
    return res


def small_astm(scale: float = 8.0 / 19.0) -> Case:
    """astm_square's specimen and grips at a smaller `scale` (lattice units
    per mm), the right grip pulled by 1 in x (the elastic rule on the square
    lattice, FEM at ν = 0.3): the refinement study's dog-bone (astm_square
    itself has scale 30/19)."""
    shape = ASTMD638("I", scale=scale)
    left, right = shape.grips()
    return Case(
        name="astm_refinement", description=f"ASTM D638 Type I at scale {scale:g}, pulled 1.",
        shape=shape, lattice=Lattice("square"), rule=Rule("elastic"), steps=1,
        leaders=(
            LeaderRegion("left grip", left),
            LeaderRegion("right grip", right, Program(velocity=(1.0, 0.0), ramp_steps=1)),
        ),
        fem=FEMSettings(nu=0.3),
    )


def local_orders(levels: list[Level]) -> list[float]:
    """The order between each pair of successive levels (coarse first)."""
    a = np.array([lv.a for lv in levels])
    e = np.array([lv.error_rms for lv in levels])
    return [float(v) for v in np.log(e[:-1] / e[1:]) / np.log(a[:-1] / a[1:])]


# ------------------------------------------- manufactured: held square ---
#: The held square's side and spacings, and its FEM reference's mesh size.
HELD_SIDE = 1.0
HELD_SPACINGS = (1 / 4, 1 / 8, 1 / 16, 1 / 32)
HELD_H = 1 / 48


def bent_and_sheared(points, side: float = HELD_SIDE) -> np.ndarray:
    """A smooth finite-strain map of the square [0, side]², displacements
    (M, 2) at reference points (M, 2): a stretch and shear of x growing
    with y, a bend of y growing with x (displacement gradient components
    up to 0.61, the Green strain's largest principal value 0.79 at the
    corner (side, side); J from 1 to 1.4)."""
    X, Y = np.asarray(points, dtype=float).T / side
    ux = 0.2 * np.sin(0.5 * np.pi * Y) * X + 0.1 * X**2
    uy = -0.15 * X**2 + 0.1 * np.sin(np.pi * X) * Y
    return side * np.column_stack([ux, uy])


def _edges_held(a: float, rule: Rule, side: float) -> Case:
    """The square with its four edges as leader regions (at rest)."""
    edges = (("left", Box(xmax=0.0)), ("right", Box(xmin=side)), ("bottom", Box(ymax=0.0)), ("top", Box(ymin=side)))
    return Case(
        name="held_square", description=f"Square {side:g} x {side:g}, every boundary site held by a smooth map.",
        shape=Rectangle(side, side), lattice=Lattice("square", a=a), rule=rule, steps=1,
        leaders=tuple(LeaderRegion(name, box) for name, box in edges),
        fem=FEMSettings(model=rule.model, nu=rule.nu, plane=rule.plane, order=REFERENCE_ORDER, h=HELD_H * side),
    )


def held_square(a: float, rule: Rule, side: float = HELD_SIDE, displacement=bent_and_sheared) -> Case:
    """The held square at spacing `a` under `rule`: every boundary site a
    leader region of its own, moved in one step to ``displacement`` of its
    reference position; the FEM settings carry the rule's energy, ν and
    plane (P2, h = `HELD_H` · side)."""
    edges = _edges_held(a, rule, side)
    model = engines.pbd().build_model(edges)
    p = np.asarray(model.reference)[model.leader]
    d = displacement(p, side)
    leaders = tuple(LeaderRegion(f"boundary site {i}", Box(x, x, y, y), Program((dx, dy), 1))
                    for i, ((x, y), (dx, dy)) in enumerate(zip(p.tolist(), d.tolist())))
    return dataclasses.replace(edges, leaders=leaders)


def held_refinement(rule: Rule, spacings=HELD_SPACINGS, *, h: float = HELD_H, side: float = HELD_SIDE,
                    reference_model: str | None = None, displacement=bent_and_sheared) -> list[Level]:
    """The elastic `rule`'s exact equilibrium on the held square at each
    spacing against one FEM reference (P2 at mesh size h · side, the same
    map on the whole boundary; its model the rule's energy unless
    `reference_model` names another): error RMS over the followers / the
    largest boundary displacement."""
    case = _edges_held(spacings[0], rule, side)
    settings = dataclasses.replace(case.fem, h=h * side, model=reference_model or case.fem.model)
    reference = solve_held(case.shape, lambda q: displacement(q, side), settings)
    label = f"{rule.name} ({rule.model})"
    out = []
    for a in spacings:
        c = held_square(a, rule, side, displacement)
        model, sites = pbd_field(c)
        err = rms_distance(sites.u, reference.displacement_at(sites.points), c.max_leader_displacement())
        out.append(Level("square", label, float(a), model.n_body, err))
    return out


def held_section(doc, quick: bool = False) -> None:
    """The held square's table: the linear and the neo-Hookean elastic rule
    against FEM of their own energy, error and order at each spacing."""
    spacings = HELD_SPACINGS[:3] if quick else HELD_SPACINGS
    h = 2 * HELD_H if quick else HELD_H
    runs = [held_refinement(Rule("elastic", model=m), spacings, h=h) for m in ("linear", "neo-hookean")]
    doc.para(
        "Manufactured case: the unit square on the square lattice, every boundary site a leader held by one smooth "
        "finite-strain map (`bent_and_sheared`: Green strain up to 0.79), against FEM (P2, "
        f"h = {h:.3g}, the same map on the whole boundary) of the rule's own energy (ν = 0.3, plane stress). No "
        "free edge and no clamp corner: the elastic rule converges at O(a²). Error: RMS over the followers / "
        "largest boundary displacement; order: between successive spacings."
    )
    rows = []
    for i, a in enumerate(spacings):
        row = [f"{a:g}", str(runs[0][i].n_sites)]
        for lv in runs:
            order = local_orders(lv)[i - 1] if i else float("nan")
            row += [_fmt(lv[i].error_rms), f"{order:.2f}" if i else ""]
        rows.append(row)
    doc.table(["a", "body sites", "linear rule / linear FEM", "order", "neo-Hookean rule / neo-Hookean FEM", "order"], rows)


# ------------------------------------------------- model-form residual ---
NOTCHED_STRIP = Path(__file__).resolve().parents[3] / "docs" / "examples" / "notched_strip.toml"


@dataclass(frozen=True)
class Residual:
    """The model-form residual of one rule at one spacing: the RMS error
    left at ν_fit (how well the best isotropic continuum explains the field)."""

    rule: str
    a: float
    n_sites: int
    nu_fit: float
    error_rms_at_fit: float


def model_form_residuals(case: Case, rules, *, levels=LEVELS, h: float = 0.4, order: int = 2,
                         xatol: float = 1e-4, scan=None) -> list[Residual]:
    """ν_fit and the error left there for each rule and refinement level of
    `case` (exact equilibria; linear FEM solvers shared across levels)."""
    solvers: dict[float, object] = {}
    d = case.leader_displacements(case.steps)
    scale = case.max_leader_displacement()
    out = []
    for rule in rules:
        for f in levels:
            c = refined(dataclasses.replace(case, rule=rule), f)
            model, sites = pbd_field(c)
            fields: dict[float, np.ndarray] = {}

            def err(nu, sites=sites, fields=fields):
                nu = float(nu)
                if nu not in fields:
                    if nu not in solvers:
                        solvers[nu] = engines.fem_linear_solver(case, nu=nu, order=order, h=h, plane=case.fem.plane)
                    fields[nu] = solvers[nu].solve(d).displacement_at(sites.points)
                return rms_distance(sites.u, fields[nu], scale)

            res = fit_nu(err, xatol=xatol) if scan is None else fit_nu(err, xatol=xatol, scan=scan)
            out.append(Residual(rule.name, c.lattice.a, model.n_body, res.nu, res.error_rms))
    return out


@dataclass(frozen=True)
class Split:
    """The comparison's error split at one spacing (`error_split_by_spacing`):
    the residual at ν_fit, its lattice part (PBD equilibrium against the
    rule's continuum limit on the case's shape) and its model-form part
    (that limit against elasticity at ν_fit), each RMS over the followers
    / pull."""

    a: float
    n_sites: int
    nu_fit: float
    error_rms_at_fit: float
    error_rms_lattice: float
    error_rms_model: float


def error_split_by_spacing(case: Case, levels=LEVELS) -> list[Split]:
    """`compare`'s error split of `case` at spacings a / f, f in `levels`
    (exact equilibria, the FEM and the continuum limit on the case's shape
    with compare's clamp line): the model-form part, the a -> 0 limit of
    the residual, should not move with a; the lattice part should shrink."""
    out = []
    for f in levels:
        m = compare_case(refined(case, f), lag=False).metrics
        out.append(Split(case.lattice.a / f, int(m["n_sites"]),
                         float(m["nu_fit"]), float(m["error_rms_at_fit"]), float(m["error_rms_lattice"]),
                         float(m["error_rms_model"])))
    return out


def residual_figure(rows: list[Residual], path: Path, title: str) -> Path:
    """Model-form residual against spacing, one curve per rule (log-log)."""
    fig, ax = figure(figsize=(7.0, 3.8))
    for rule in dict.fromkeys(r.rule for r in rows):
        sel = [r for r in rows if r.rule == rule]
        a = [r.a for r in sel]
        e = [r.error_rms_at_fit for r in sel]
        ax.loglog(a, e, "o-", label=f"{rule} (order {fit_order(a, e):.2f})")
    ax.set_xlabel("lattice spacing a (specimen units)")
    ax.set_ylabel("RMS error at ν_fit / d")
    ax.set_title(title)
    ax.invert_xaxis()
    legend_outside(ax)
    return save_figure(fig, path)


# ------------------------------------------------------------- report ---
def _fmt(v) -> str:
    return f"{v:.3g}" if np.isfinite(v) else "n/a"


def report_section(doc, out: Path, quick: bool = False) -> None:
    """The refinement study's report section: the error tables of the
    elastic, barycentre and Poisson rules on the clamped rectangle and a
    dog-bone, and the notched strip's model-form residual figure."""
    doc.heading("Refinement: the elastic rule against the paper's rules")
    doc.para(
        "Each shape is filled by lattices of spacing a, a/2, a/4; each level's exact PBD equilibrium is compared "
        "with one linear FEM reference (P2, fine mesh, plane stress, the elastic rule's ν = 0.3). Error: RMS of "
        "|u_pbd - u_fem| over the followers / largest leader displacement; order: least-squares slope of log error "
        "against log a. The elastic rule's equilibrium is the P1 finite element on the lattice's triangulation; "
        "the barycentre and Poisson rules are not elasticity at ν = 0.3 in the bulk, so their error against it "
        "levels off (or grows) where the bulk dominates."
    )
    lattices = LATTICES_STUDIED
    specs = [
        ("clamped rectangle 8 x 4 (clamp bands 1)", clamped_rectangle(band=1.0), 0.2,
         [Rule("elastic"), Rule("barycentre"), Rule("poisson", K=0.05)]),
        ("ASTM D638 Type I at scale 6/19" if quick else "ASTM D638 Type I at scale 8/19",
         small_astm(scale=6 / 19 if quick else 8 / 19), 0.5 if quick else 0.25,
         [Rule("elastic"), Rule("barycentre"), get_case("astm_square_poisson").rule]),  # the catalogue's K
    ]
    for title, case, h, rules in specs:
        lv = study(case, lattices, rules, h=h)
        od = orders(lv)
        head = ["lattice", "rule"] + [f"error a = {a:g}" for a in sorted({v.a for v in lv if v.lattice == 'square'}, reverse=True)] + ["order"]
        rows = []
        for lat in lattices:
            for rule in rules:
                sel = [v for v in lv if v.lattice == lat.kind and v.rule == rule.name]
                rows.append([lat.kind, rule.name] + [_fmt(v.error_rms) for v in sel] + [f"{od[(lat.kind, rule.name)]:.2f}"])
        doc.para(f"{title}; FEM reference P2, h = {h:g}.")
        doc.table(head, rows)
    held_section(doc, quick)
    split_section(doc, quick)
    if NOTCHED_STRIP.is_file():
        case = load_case(NOTCHED_STRIP)
        levels = (1, 2) if quick else LEVELS
        # quick: a coarser P2 reference (h 0.8, not 0.4): each ν of the fit is a new factorisation
        fem_h = 0.8 if quick else 0.4
        res = model_form_residuals(case, [Rule("barycentre"), Rule("elastic")], levels=levels, h=fem_h)
        path = residual_figure(res, out / "refinement" / "notched_strip_residual.png",
                               "notched strip (docs/guide.md): model-form residual")
        doc.figures([path], caption=(
            f"Notched strip of docs/guide.md (hexagonal lattice; FEM reference P2, h = {fem_h:g}): the RMS error "
            "left at ν_fit, per rule and spacing. "
            + "; ".join(f"{r.rule} a = {r.a:g}: ν_fit {_fmt(r.nu_fit)}, residual {_fmt(r.error_rms_at_fit)}" for r in res)
        ))


def split_section(doc, quick: bool = False) -> None:
    """astm_square's error split at a, a/2 (and a/4 unless `quick`): the
    model-form part, posed on the specimen's shape, is the same at every
    spacing; the lattice part is what refinement changes."""
    rows = error_split_by_spacing(get_case("astm_square"), levels=(1, 2) if quick else LEVELS)
    doc.para(
        "astm_square's residual at ν_fit split through the barycentre rule's continuum limit, posed on the "
        "specimen's shape with compare's clamp line (exact equilibria; linear FEM and continuum P2 on the case's "
        "h): the model-form part is the a → 0 limit of the residual, the same at every spacing; the lattice part "
        "holds the lattice's sampling of the shape. Each column RMS over the followers / pull."
    )
    doc.table(["a", "follower sites", "ν_fit", "error at ν_fit", "lattice error", "model-form error"],
              [[f"{r.a:g}", str(r.n_sites), f"{r.nu_fit:.4f}", _fmt(r.error_rms_at_fit), _fmt(r.error_rms_lattice),
                _fmt(r.error_rms_model)] for r in rows])


#: The lattices of the refinement study.
LATTICES_STUDIED = (Lattice("square"), Lattice("hexagonal"), Lattice("centred_rectangular", b=1.5))
