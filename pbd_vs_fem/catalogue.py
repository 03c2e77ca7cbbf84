"""The paper's cases, under the stable names of CASES.md.

Parameters the paper gives are binding (speeds, step counts, fracture
distances, lattices, neighbourhoods, rules); those it leaves open (sizes,
which sites lead, the Poisson coefficient K, the second spacing of the
centred rectangular and oblique lattices) are chosen here and said so in
each description.

Site numbers: the paper numbers body sites 1, 2, ... (its Figure 5). This
project numbers them x-major, 1-based (column by column from the left,
bottom to top): the shear square of 17 x 17 sites then has the paper's
sites 4 and 133 one below and one above the centre line, as the paper says.
Where no size reproduces the paper's numbering, the tracked site is chosen
by position and labelled with the paper's number.
"""

from __future__ import annotations

import dataclasses
import difflib

from .case import Case, Fracture, LeaderRegion, Lattice, Neighbours, Program, Rule, Tracked, FEMSettings
from .geometry import ASTMD638, Box, Rectangle

# ---------------------------------------------------------------- shear ---
_SHEAR_SIZE = 16.0  # 17 x 17 sites on the square lattice of spacing 1
_SHEAR_NOTE = (
    "Square specimen 16 x 16 (17 x 17 square-lattice sites); leaders: the bottom row, "
    "held, and the top row, moved +x at 0.1/step for 100 steps (paper: shear at 0.1 "
    "unit/step; which rows lead is chosen here)."
)
# The paper gives no K. The coupling is a source for the harmonic y field,
# so its effect grows with the pull and with the square of the length:
# K is chosen per specimen for a visible lateral contraction of a few
# units, which on astm_rect_centred_cn5_poisson carries the tracked sites
# across the centre line as the paper reports (Fig. 29).
_POISSON_K = 0.02  # shear square: 16 units, pull 10
_POISSON_K_ASTM = 3e-4  # ASTM: 180 units between grips, pull 375


def _shear(name, lattice, neighbours, rule, description, fracture=None, steps=100, saved=(2, 45, 85, 100), field="pe2", tracked=()):
    L = _SHEAR_SIZE
    band = 0.5 * lattice.a
    return Case(
        name=name,
        description=description + " " + _SHEAR_NOTE,
        shape=Rectangle(L, L),
        lattice=lattice,
        neighbours=neighbours,
        rule=rule,
        leaders=(
            LeaderRegion("bottom", Box(ymax=band)),
            LeaderRegion("top", Box(ymin=L - band), Program(velocity=(0.1, 0.0), ramp_steps=100)),
        ),
        fracture=fracture,
        steps=steps,
        saved_steps=saved,
        tracked=tracked,
        figure_field=field,
        fem=FEMSettings(h=1.0),
    )


_SHEAR_TRACKED = (Tracked("j=4", 0.0, 3.0), Tracked("j=133", 7.0, 13.0))

# -------------------------------------------------------------- tensile ---
_TENSILE_SIZE = 20.0
_TENSILE_NOTE = (
    "Sample {w:g} x {h:g} (size chosen here); leaders: {who}, moved +x at {v}/step for "
    "{n} steps; no other site is held (paper: leaders on the right)."
)


def _tensile(name, lattice, neighbours, description, threshold=6.0, speed=0.5, steps=150, saved=(1, 36, 37, 38, 40, 100), tracked=(), second=None, leaders=None, shape=None):
    L = _TENSILE_SIZE
    shape = shape or Rectangle(L, L)
    who = "the sites within half a spacing of the right edge"
    if leaders is None:
        leaders = (
            LeaderRegion(
                "right",
                Box(xmin=shape.bounds[2] - 0.5 * lattice.a),
                Program(velocity=(speed, 0.0), ramp_steps=150),
            ),
        )
    else:
        who = "the sites of the leader box " + ", ".join(
            f"{k} = {getattr(leaders[0].region, k):g}" for k in ("xmin", "ymin", "ymax")
        )
    return Case(
        name=name,
        description=description + " " + _TENSILE_NOTE.format(w=shape.bounds[2], h=shape.bounds[3], who=who, v=speed, n=150),
        shape=shape,
        lattice=lattice,
        neighbours=neighbours,
        rule=Rule(),
        leaders=leaders,
        fracture=Fracture(first_shell=threshold, second_shell=second),
        steps=steps,
        saved_steps=saved,
        tracked=tracked,
        figure_field="pe1",
    )


# ----------------------------------------------------------------- ASTM ---
#: ASTM D638 Type I scaled so the grip width W0 is 30 lattice units (the
#: paper's central line is y = 15).
ASTM_SHAPE = ASTMD638("I", scale=30.0 / 19.0)
_ASTM_SPEED = 2.5
_ASTM_PULL_STEPS = 150
_ASTM_RELAX_STEPS = 2500
_ASTM_NOTE = (
    "ASTM D638 Type I scaled to a 30-unit grip width (1 mm = 30/19 units; L0 = 260.5); "
    "leaders: both grips (from each end to the distance between grips), the left held, "
    "the right pulled +x at {v}/step for 150 steps, then 2500 relaxation steps."
)
_ASTM_TRACKED = (Tracked("j=344", 130.0, 10.0), Tracked("j=354", 130.0, 20.0))


def _astm(name, lattice, neighbours, rule, description, shape=ASTM_SHAPE, fracture=None, speed=_ASTM_SPEED, saved=(1, 40, 160, 2500), tracked=()):
    left, right = ASTM_SHAPE.grips()  # a rectangular sample of the same length has the same grips
    return Case(
        name=name,
        description=description + " " + _ASTM_NOTE.format(v=speed),
        shape=shape,
        lattice=lattice,
        neighbours=neighbours,
        rule=rule,
        leaders=(
            LeaderRegion("left grip", left),
            LeaderRegion("right grip", right, Program(velocity=(speed, 0.0), ramp_steps=_ASTM_PULL_STEPS)),
        ),
        fracture=fracture,
        steps=_ASTM_PULL_STEPS + _ASTM_RELAX_STEPS,
        saved_steps=saved,
        tracked=tracked,
        figure_field="pe1",
        gauge=ASTM_SHAPE.gauge(),
        fem=FEMSettings(h=2.0),
    )


SQ = Lattice("square")
HEX = Lattice("hexagonal")
HONEY = Lattice("honeycomb")
CRECT = Lattice("centred_rectangular", a=1.0, b=1.5)
OBL = Lattice("oblique", a=1.0, b=1.2, angle=75.0)
CN = Neighbours()
CN5 = Neighbours(k=5)
G2 = Neighbours(second_shell=True)
_CRECT_NOTE = "Centred rectangular cell 1 x 1.5 (chosen), so the six nearest are the four cell centres and the two x-neighbours."

_OBLIQUE_SHAPE = Rectangle(20.0, 12.0)

_ALL = [
    # a) shear
    _shear("shear_square", SQ, CN, Rule(), "Shear, square lattice, barycentre (Fig. 2).", tracked=_SHEAR_TRACKED),
    _shear("shear_honeycomb", HONEY, CN, Rule(), "Shear, honeycomb lattice (bond length 1), barycentre (Fig. 3)."),
    _shear(
        "shear_square_poisson", SQ, CN, Rule("poisson", K=_POISSON_K),
        f"Shear, square lattice, Poisson rule K = {_POISSON_K} (chosen) (Figs. 4-6: y(t) of sites 4 and 133).",
        tracked=_SHEAR_TRACKED,
    ),
    _shear(
        "shear_square_poisson_2g", SQ, G2, Rule("poisson", K=_POISSON_K),
        f"Shear, square lattice, second gradient, Poisson rule K = {_POISSON_K} (chosen) (Figs. 7-8).",
        tracked=_SHEAR_TRACKED,
    ),
    _shear(
        "shear_square_fracture", SQ, CN, Rule(),
        "Shear with fracture at 2.5, fictitious points neutral (s = 1), square lattice, PE1 (Fig. 9); "
        "run to step 114 as the figure shows. Under the Jacobi step the bond from the top row to the "
        "next peaks at 2.30 (intermediate configuration, step 100; 2.30 on a 34 x 34 specimen too), "
        "so at the paper's threshold no bond breaks here; a threshold of 2.0 breaks the top row "
        "loose from step 73.",
        fracture=Fracture(first_shell=2.5), steps=114, saved=(2, 45, 85, 114), field="pe1",
    ),
    # b) tensile
    _tensile(
        "tensile_square_fracture", SQ, CN,
        "Tensile test with fracture at 6, square lattice (Figs. 10-11: x(t) of the central site, "
        "labelled j=109 after the paper).",
        tracked=(Tracked("j=109", 10.0, 10.0),),
    ),
    _tensile(
        "tensile_rect_centred_2g_fracture", CRECT, G2,
        "Tensile test with fracture at 6 in both shells, centred rectangular lattice, second gradient "
        f"(Figs. 12-13: x(t) of a central site next to the leaders, labelled j=214). {_CRECT_NOTE}",
        second=6.0, saved=(1, 23, 33, 38, 40, 63), tracked=(Tracked("j=214", 19.0, 10.5),),
    ),
    _tensile(
        "tensile_rect_centred_cn5_fracture", CRECT, CN5,
        f"Tensile test with fracture at 6, centred rectangular lattice, k = 5 neighbours (Fig. 14). {_CRECT_NOTE}",
        saved=(1, 23, 33, 38, 40, 63), tracked=(Tracked("j=214", 19.0, 10.5),),
    ),
    _tensile(
        "tensile_hexagonal_fracture", HEX, CN,
        "Tensile test with fracture at 6, hexagonal (triangular) lattice (Fig. 15).",
        saved=(1, 42, 47, 80),
    ),
    _tensile(
        "tensile_oblique_fracture", OBL, CN,
        "Tensile test with fracture at 10, speed 0.4, oblique lattice (a = 1, b = 1.2, 75 degrees, chosen) on "
        "a 20 x 12 sample; five leaders at the right edge about mid-height, asymmetric to the frame (Figs. 16-17).",
        threshold=10.0, speed=0.4, steps=200, saved=(1, 32, 55, 82, 90, 101, 113, 200),
        shape=_OBLIQUE_SHAPE,
        leaders=(
            LeaderRegion(
                "right",
                Box(xmin=19.0, ymin=3.2, ymax=8.2),
                Program(velocity=(0.4, 0.0), ramp_steps=150),
            ),
        ),
    ),
    _tensile(
        "tensile_honeycomb_fracture", HONEY, CN,
        "Tensile test with fracture at 6, honeycomb lattice, first gradient (Fig. 18).",
        saved=(1, 22, 40, 54),
    ),
    _tensile(
        "tensile_honeycomb_2g_fracture", HONEY, G2,
        "Tensile test with fracture at 6 in both shells, honeycomb lattice, second gradient (Fig. 19).",
        second=6.0, saved=(1, 22, 40, 54),
    ),
    # c) ASTM D638
    _astm("astm_square", SQ, CN, Rule(), "ASTM D638 tensile test, square lattice, barycentre (Fig. 20).", tracked=_ASTM_TRACKED),
    _astm(
        "astm_square_rectangle", SQ, CN, Rule(),
        "The same test on a rectangular sample of the dog-bone's overall size, square lattice (Fig. 21).",
        shape=Rectangle(ASTM_SHAPE.dim("L0"), ASTM_SHAPE.dim("W0")), saved=(2500, 2650),
    ),
    _astm("astm_square_2g", SQ, G2, Rule(), "ASTM D638, square lattice, second gradient (Fig. 22).", saved=(2500, 2650)),
    _astm("astm_rect_centred", CRECT, CN, Rule(), f"ASTM D638, centred rectangular lattice (Fig. 23). {_CRECT_NOTE}"),
    _astm("astm_rect_centred_cn5", CRECT, CN5, Rule(), f"ASTM D638, centred rectangular lattice, k = 5 (Fig. 24). {_CRECT_NOTE}"),
    _astm("astm_honeycomb", HONEY, CN, Rule(), "ASTM D638, honeycomb lattice (bond length 1) (Fig. 25)."),
    _astm(
        "astm_square_poisson", SQ, CN, Rule("poisson", K=_POISSON_K_ASTM),
        f"ASTM D638, square lattice, Poisson rule K = {_POISSON_K_ASTM} (chosen) (Fig. 26).", tracked=_ASTM_TRACKED,
    ),
    _astm(
        "astm_square_poisson_2g", SQ, G2, Rule("poisson", K=_POISSON_K_ASTM),
        f"ASTM D638, square lattice, second gradient, Poisson rule K = {_POISSON_K_ASTM} (chosen) (Fig. 27).",
        tracked=_ASTM_TRACKED,
    ),
    _astm(
        "astm_rect_centred_cn5_poisson", CRECT, CN5, Rule("poisson", K=_POISSON_K_ASTM),
        f"ASTM D638, centred rectangular lattice, k = 5, Poisson rule K = {_POISSON_K_ASTM} (chosen) "
        f"(Figs. 28-29: y(t) of two sites symmetric about y = 15, labelled j=344 and j=354). {_CRECT_NOTE}",
        saved=(1, 40, 100, 120, 160, 2500), tracked=_ASTM_TRACKED,
    ),
    _astm(
        "astm_square_elastic", SQ, CN, Rule("elastic", nu=0.3, plane="stress"),
        "ASTM D638, square lattice, the elastic rule (beyond the paper): block-Jacobi step of the lattice's "
        "P1 stiffness at nu = 0.3, plane stress, damping 0.6; its equilibrium is the P1 FEM solution on the "
        "lattice.",
        tracked=_ASTM_TRACKED,
    ),
    dataclasses.replace(_astm(
        "astm_square_neo_hookean", SQ, CN, Rule("elastic", nu=0.3, plane="stress", model="neo-hookean"),
        "ASTM D638, square lattice, the elastic rule on the neo-Hookean energy (beyond the paper): each follower "
        "balances the compressible neo-Hookean forces of its lattice triangles (the FEM's energy, nu = 0.3, plane "
        "stress, damping 0.6); its equilibrium is the lattice's finite-strain solution, compared with "
        "neo-Hookean FEM.",
        tracked=_ASTM_TRACKED,
    ), fem=FEMSettings(h=2.0, model="neo-hookean")),
    _astm(
        "astm_rect_centred_cn5_fracture", CRECT, CN5, Rule(),
        f"ASTM D638 with fracture at 11, speed 0.6, centred rectangular lattice, k = 5 (Fig. 30). {_CRECT_NOTE}",
        fracture=Fracture(first_shell=11.0), speed=0.6,
    ),
]

#: Every catalogue case by name, in the order of CASES.md.
CASES: dict[str, Case] = {c.name: c for c in _ALL}


def get_case(name: str) -> Case:
    """The catalogue case called `name`."""
    try:
        return CASES[name]
    except KeyError:
        near = difflib.get_close_matches(name, CASES, n=1)
        hint = f" (did you mean {near[0]!r}?)" if near else ""
        raise ValueError(
            f"unknown case {name!r}{hint}; accepted: a catalogue name (see `pbd-vs-fem cases`) or a .toml case file"
        ) from None
