"""Variants: choices the paper leaves open that no reading varies (the
shear specimens' size, the Poisson K, which row of the Poisson shear
moves, da's form in the Poisson rule), each tried at one alternative under
the default reading. A variant changes the cases it names or whose rule it
concerns, every such case at once (as a reading does); the verdicts of the
claims that read a changed case are shown beside the default's and not
counted."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Callable, Optional

from ....case import Case
from ....geometry import Box, Rectangle
from ....pbd import rules
from ....rule_kinds import DA_FORMS


@dataclass(frozen=True)
class Variant:
    """One alternative for a choice the paper leaves open: `choice` names
    the choice, `alternative` the value tried, `alter` maps a case to the
    case under the variant (None: the variant does not concern it)."""

    name: str
    choice: str
    alternative: str
    alter: Callable[[Case], Optional[Case]]


def resized_square(case: Case, side: float) -> Case:
    """`case` (a square specimen `Rectangle(L, L)`) on a `side` x `side`
    square: the leader regions that hold the top edge move up with it, the
    tracked sites stay where they are."""
    if not isinstance(case.shape, Rectangle) or case.shape.width != case.shape.height:
        raise ValueError(f"case {case.name!r} has shape {case.shape!r}; accepted: a square Rectangle")
    shift = float(side) - float(case.shape.height)

    def moved(r):
        b = r.region
        if b.ymin > 0 and b.ymax == float("inf"):  # a band along the top edge
            return dataclasses.replace(r, region=Box(b.xmin, b.xmax, b.ymin + shift, b.ymax))
        return r

    return dataclasses.replace(case, shape=Rectangle(float(side), float(side)),
                               leaders=tuple(moved(r) for r in case.leaders))


#: The shear specimens whose size Fig. 3's comparison rests on.
SHEAR_SIZED = ("shear_square", "shear_honeycomb")
#: The side tried for them (the catalogue's: 16): 16 + 9, three periods of
#: the honeycomb's rows in y, so that its top edge is again one row of
#: leaders (at 24, the band of half a spacing would hold two).
SHEAR_SIDE = 25.0
#: The factor the Poisson K is tried at.
K_FACTOR = 2.0


def _shear_side(case: Case) -> Optional[Case]:
    return resized_square(case, SHEAR_SIDE) if case.name in SHEAR_SIZED else None


def _poisson_k(case: Case) -> Optional[Case]:
    if not rules.lookup(case.rule).lateral:
        return None
    return dataclasses.replace(case, rule=dataclasses.replace(case.rule, K=case.rule.K * K_FACTOR))


#: The Poisson shear cases whose leader layout Figs. 4-8 rest on.
POISSON_SHEAR = ("shear_square_poisson", "shear_square_poisson_2g")


def swapped_shear_rows(case: Case) -> Case:
    """`case` (a shear case: a held bottom row and a top row moving in x)
    with the rows' programs swapped: the bottom row moves, the top is held."""
    names = tuple(r.name for r in case.leaders)
    if names != ("bottom", "top"):
        raise ValueError(f"case {case.name!r} has leader regions {names}; accepted: ('bottom', 'top')")
    bottom, top = case.leaders
    return dataclasses.replace(case, leaders=(dataclasses.replace(bottom, program=top.program),
                                              dataclasses.replace(top, program=bottom.program)))


def _shear_rows(case: Case) -> Optional[Case]:
    return swapped_shear_rows(case) if case.name in POISSON_SHEAR else None


def with_da(case: Case, form: str) -> Optional[Case]:
    """`case` with its Poisson rule's da in `form` (`rule_kinds.DA_FORMS`);
    None for a case whose rule has no lateral coupling."""
    if not rules.lookup(case.rule).lateral:
        return None
    return dataclasses.replace(case, rule=dataclasses.replace(case.rule, da=form))


def _da_variant(form: str) -> Variant:
    default = DA_FORMS[next(iter(DA_FORMS))]
    return Variant(f"da {form}", f"da's form in the Poisson rule (the paper: \"a function of the distance from the "
                   f"central axis\"; {default.formula} here)",
                   f"{DA_FORMS[form].formula}, {DA_FORMS[form].reading}; every Poisson case",
                   lambda case: with_da(case, form))


#: The variants tried, by name.
VARIANTS: dict[str, Variant] = {
    "shear side 25": Variant("shear side 25", "the shear specimens' size (the paper gives none; 16 x 16 here)",
                             f"{SHEAR_SIDE:g} x {SHEAR_SIDE:g}, both lattices", _shear_side),
    "Poisson K x 2": Variant("Poisson K x 2", "the Poisson K (the paper gives none; chosen per specimen here)",
                             f"K x {K_FACTOR:g} in every Poisson case", _poisson_k),
    "bottom row moves": Variant("bottom row moves", "which rows lead in the Poisson shear (the paper draws no "
                                "layout; the top row moves here)", "the bottom row moves, the top is held",
                                _shear_rows),
    **{f"da {form}": _da_variant(form) for form in list(DA_FORMS)[1:]},
}


def variant_cases(variant: Variant, cases: dict) -> dict:
    """{name: case under `variant`} of the `cases` ({name: Case}) it changes."""
    out = {}
    for n, c in cases.items():
        alt = variant.alter(c)
        if alt is not None:
            out[n] = alt
    return out
