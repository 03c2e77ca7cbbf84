"""The follower rules as plain data: what each rule is, which `Rule`
parameters it reads, and their checks.

The case schema (`case.Rule`) validates a rule here; the PBD engine
(`pbd.rules`) builds each rule's operator from the same `RuleKind`. Every
other module asks a rule's kind what the rule is instead of comparing its
name.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np


@dataclass(frozen=True)
class RuleKind:
    """What a follower rule is.

    Attributes
    ----------
    name : the rule's name in a case (`Rule.name`)
    summary : one line for listings
    linear : the step is affine in the intermediate configuration with an
        operator that does not depend on it (fracture aside)
    componentwise : the step is one operator W applied to u_x and to u_y
        (the engine's per-coordinate product); False for `poisson`
        (lateral coupling after W) and `elastic` (2x2 blocks)
    weights : how a neighbour's vote is weighted: 'uniform', 'distance'
        (current length), or 'stiffness' (2x2 blocks of a P1 stiffness)
    lateral : the Poisson coupling y_j += K u_x,j da_j follows the votes
        (da's form: `DA_FORMS`)
    params : the `Rule` fields the rule reads beside `name`
    """

    name: str
    summary: str
    linear: bool
    componentwise: bool
    weights: str
    lateral: bool = False
    params: tuple[str, ...] = ("anchored",)

    @property
    def coupled(self) -> bool:
        """x and y interact in the step."""
        return not self.componentwise

    @property
    def exact_equilibrium(self) -> bool:
        """`equilibrium` can solve the relaxed state directly (linear rules,
        cases without fracture; see `has_exact_equilibrium`)."""
        return self.linear

    @property
    def reads_configuration(self) -> bool:
        """The weights read the current configuration (bond lengths), so the
        operator is refilled every step."""
        return self.weights == "distance"


#: The rules, in listing order.
REGISTRY: dict[str, RuleKind] = {
    r.name: r
    for r in (
        RuleKind("barycentre", "the mean of the neighbours' votes", True, True, "uniform"),
        RuleKind("distance_weighted", "votes weighted by the current distance (Hooke-like)", False, True, "distance"),
        RuleKind("poisson", "barycentre, then y += K u_x da (lateral coupling)", True, False, "uniform", True,
                 ("K", "K_scaling", "anchored", "da")),
        RuleKind("elastic", "block-Jacobi step of the lattice's P1 elastic stiffness (nu chosen)", True, False,
                 "stiffness", False, ("nu", "plane", "damping", "model")),
    )
}

#: The elastic rule's defaults; `ELASTIC_DAMPING` makes the relaxation
#: converge on every lattice and nu: lambda_max(D^-1 K) <= 3 for any P1
#: stiffness (three nodes per triangle), so omega * lambda_max <= 1.8 < 2.
ELASTIC_NU = 0.3
ELASTIC_PLANE = "stress"
ELASTIC_DAMPING = 0.6


@dataclass(frozen=True)
class ElasticModel:
    """An energy of the elastic rule (`Rule.model`): `finite_strain` says
    its step and equilibrium are nonlinear (`pbd.elastic_neohookean`)
    rather than the linear P1 operator."""

    name: str
    summary: str
    finite_strain: bool


#: The elastic rule's energies; the first is the default.
ELASTIC_MODELS: dict[str, ElasticModel] = {
    m.name: m
    for m in (
        ElasticModel("linear", "P1 linear elasticity on the lattice triangles (small strain)", False),
        ElasticModel("neo-hookean", "the FEM's compressible neo-Hookean energy on the lattice triangles", True),
    )
}


def elastic_model(rule) -> ElasticModel | None:
    """The `ElasticModel` of an elastic `Rule`; None for the other rules."""
    if lookup(rule).weights != "stiffness":
        return None
    return ELASTIC_MODELS[rule.model]


def names() -> tuple[str, ...]:
    """The accepted rule names."""
    return tuple(REGISTRY)


def lookup(rule) -> RuleKind:
    """The `RuleKind` of a rule name or a `Rule`."""
    name = getattr(rule, "name", rule)
    try:
        return REGISTRY[name]
    except (KeyError, TypeError):
        raise ValueError(f"unknown rule {name!r}; accepted: {', '.join(REGISTRY)}") from None


def has_exact_equilibrium(case) -> bool:
    """Whether `equilibrium` solves the relaxed state of `case` directly:
    a linear rule and no fracture (bonds break along the path)."""
    return lookup(case.rule).exact_equilibrium and case.fracture is None


@dataclass(frozen=True)
class DaForm:
    """A form of the Poisson rule's da (`Rule.da`), which the paper gives
    only as "a function of the distance from the central axis".

    `profile(d, h)` is da at sites of signed distance d = y0 - y_c from the
    body's central axis (y_c its mid-height, h > 0 its half-height),
    `formula` the same in words; `reading` says how the form reads the
    paper's words. Every form is odd in d with da <= 0 above the axis: "the y
    coordinate of points above this axis decrease ... while below they are
    increased" (Figs. 4-6).
    """

    name: str
    formula: str
    reading: str
    profile: Callable[[np.ndarray, float], np.ndarray]


def _da_sign(d: np.ndarray, h: float) -> np.ndarray:
    # a site on the axis (to round-off of the mid-height) is on neither side
    return np.where(np.abs(d) <= 1e-9 * h, 0.0, -np.sign(d))


#: The forms of da, the default first. (The unscaled distance, da = -(y0 - y_c),
#: is no form of its own: it is the linear form at K h, a choice of K.)
DA_FORMS: dict[str, DaForm] = {
    f.name: f
    for f in (
        DaForm("linear", "da = -(y0 - y_c)/h",
               "proportional to the signed distance, -1 to 1 from edge to edge, as a uniform lateral strain",
               lambda d, h: -d / h),
        DaForm("sign", "da = -sign(y0 - y_c)",
               "the same at every distance, only the side given (as the sentence of Figs. 4-6 gives it)",
               _da_sign),
    )
}


def da_form(rule) -> DaForm:
    """The `DaForm` of a `Rule` (its `da`)."""
    return DA_FORMS[rule.da]


_UNUSED = {"K": 0.0, "K_scaling": "none", "anchored": True, "nu": None, "plane": None, "damping": None, "model": None,
           "da": next(iter(DA_FORMS))}


def nu_range(plane: str) -> str:
    """The accepted nu of the elastic rule, as text."""
    return "-1 < nu <= 0.5" if plane == "stress" else "-1 < nu < 0.5"


def check(rule) -> dict:
    """Validate a `Rule` against its kind; return the defaults to fill in
    (field -> value). Raises ValueError naming the key and what is accepted.

    Plane stress admits nu up to 0.5 inclusive (the sheet thickens freely;
    lambda* = nu / (1 - nu^2) stays finite); plane strain needs nu < 0.5
    (lambda = nu / ((1 + nu)(1 - 2 nu)) diverges). Both need nu > -1.
    """
    spec = lookup(rule)
    if not isinstance(rule.da, str) or rule.da not in DA_FORMS:
        raise ValueError(f"unknown rule.da {rule.da!r}; accepted: {', '.join(DA_FORMS)}")
    for key, unused in _UNUSED.items():
        if key in spec.params:
            continue
        v = getattr(rule, key)
        if v != unused or (unused is True and v is not True):
            users = ", ".join(repr(n) for n, r in REGISTRY.items() if key in r.params)
            raise ValueError(f"rule.{key} = {v!r} is used only by rule {users}; got rule {spec.name!r}")
    fill = {}
    if spec.weights == "stiffness":
        plane = ELASTIC_PLANE if rule.plane is None else rule.plane
        if plane not in ("stress", "strain"):
            raise ValueError(f"unknown rule.plane {plane!r}; accepted: stress, strain")
        nu = ELASTIC_NU if rule.nu is None else rule.nu
        if isinstance(nu, bool) or not isinstance(nu, (int, float)) or not (
            -1 < nu < 0.5 or (plane == "stress" and nu == 0.5)
        ):
            raise ValueError(f"rule.nu = {nu!r} is outside the accepted range {nu_range(plane)} (plane {plane})")
        om = ELASTIC_DAMPING if rule.damping is None else rule.damping
        if isinstance(om, bool) or not isinstance(om, (int, float)) or not (0 < om < 2):
            raise ValueError(f"rule.damping = {om!r} is outside the accepted range 0 < damping < 2")
        model = next(iter(ELASTIC_MODELS)) if rule.model is None else rule.model
        if model not in ELASTIC_MODELS:
            raise ValueError(f"unknown rule.model {model!r}; accepted: {', '.join(ELASTIC_MODELS)}")
        fill = {"nu": float(nu), "plane": plane, "damping": float(om), "model": model}
    return fill
