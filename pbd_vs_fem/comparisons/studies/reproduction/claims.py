"""The paper's claims as data: for every catalogue case that stands for a
figure, the quoted sentence, the figure, and the conditions on measures
that would reproduce it (`CLAIMS`); what the text says that no measure
encodes (`NOT_ENCODED`)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

from ....case import Case
from ....catalogue import CASES
from .measures import M
from .runs import BEFORE_BREAK

@dataclass(frozen=True)
class Cond:
    """`measure` `op` `value`.

    With `change_from` (a step), the measure's relative change from that
    step is compared instead. With `versus` (a case name) the other case's
    same measure under the same reading, o, enters as `compare` says:
    "ratio" compares v with value * o, "relative" |v - o| / |o| with value,
    "difference" |v - o| with value. `premise`: the condition only sets
    the claim up ("some bond broke"); `chosen`: its threshold is this
    project's reading of the sentence, not the paper's (its verdict's
    sensitivity to it is shown, the threshold moved away from or towards
    `scale_from`, the value it departs from: 1 for a ratio to the
    undeformed state, 0 otherwise).
    """

    measure: M
    op: str
    value: float = 0.0
    versus: Optional[str] = None
    change_from: Optional[int] = None
    compare: str = "ratio"
    premise: bool = False
    chosen: bool = False
    scale_from: float = 0.0

    def text(self) -> str:
        lhs = self.measure.label()
        if self.change_from is not None:
            lhs = f"|change of {lhs} from step {self.change_from}| / |value|"
        if self.versus is None:
            return f"{lhs} {self.op} {self.value:g}"
        if self.compare == "ratio":
            rhs = self.versus if self.value == 1 else f"{self.value:g} × {self.versus}"
            return f"{lhs} {self.op} {rhs}"
        if self.compare == "profile":
            return f"RMS(axial u_x profile − {self.versus}'s)@{self.measure.step} / pull {self.op} {self.value:g}"
        if self.compare == "relative":
            return f"|{lhs} − {self.versus}'s| / |{self.versus}'s| {self.op} {self.value:g}"
        return f"|{lhs} − {self.versus}'s| {self.op} {self.value:g}"


OPS = {
    "<": lambda a, b: a < b,
    ">": lambda a, b: a > b,
    ">=": lambda a, b: a >= b,
    "<=": lambda a, b: a <= b,
    "==": lambda a, b: a == b,
    "!=": lambda a, b: a != b,
    "|d|<": lambda a, b: abs(a) < b,
}


#: Why a claim no reading reproduces is not reproduced, by kind.
WHY_NOT = {
    "underspecified": "the paper leaves open a choice the verdict rests on (what is missing)",
    "does not hold": "a finding: the claim does not hold for the model the paper states (the evidence)",
    "not tried": "a reading of the paper that could reproduce it is not tried yet",
}

@dataclass(frozen=True)
class Claim:
    """What the paper says a figure shows: the quoted sentence, the figure
    and the conditions that reproduce it (`Verdict.verdict` says how they
    combine); a condition with `premise` only sets the claim up.
    `alternatives`: other readings of the sentence's words, (what the
    reading takes a word to mean, its conditions), whose verdicts are shown
    beside the claim's and not counted. `left_open`: the choices the paper
    leaves open that the verdict rests on and that no reading or variant
    (`variants`) varies yet.
    `by_construction`: why the claim holds for any model of this kind (a
    property of the model, not evidence; its verdict is counted apart).
    `why_not`: where no reading reproduces the claim, (a kind of
    `WHY_NOT`, what is missing or the evidence).
    """

    figure: str
    quote: str
    conditions: tuple[Cond, ...]
    alternatives: tuple[tuple[str, tuple[Cond, ...]], ...] = ()
    left_open: tuple[str, ...] = ()
    by_construction: str = ""
    why_not: tuple[str, str] = ()

    def __post_init__(self):
        if self.why_not and self.why_not[0] not in WHY_NOT:
            raise ValueError(f"{self.figure}: why_not kind {self.why_not[0]!r}; accepted: {', '.join(WHY_NOT)}")

    def every_condition(self) -> tuple[Cond, ...]:
        """The claim's conditions and those of its alternative readings."""
        return self.conditions + tuple(c for _, conds in self.alternatives for c in conds)


#: Measures whose threshold 1 the sentence states ("some", "larger than
#: the mean", "a delay", "they cross"); a threshold 1 of any other measure,
#: like every threshold other than 0 and 1, is chosen here.
_STATED_AT_ONE = {"attached", "reversals", "crossed_columns", "first_move", "pe2_near_leaders", "tracked_cross"}
#: Measures that are 1 at the state the claim departs from (the reference
#: width, a complete return, the moving leaders' end).
_FROM_ONE = {"neck", "return", "pe1_peak_place", "hesitation"}
#: Measures whose every threshold the sentence states ("islands": more than one piece).
_STATED = {"islands"}


def _c(name, op, value=0.0, step=-1, versus=None, change_from=None, compare="ratio", **args):
    # "some bond broke" is the premise of a claim about a crack
    premise = name == "broken"
    stated = (premise or name in _STATED or op in ("==", "!=") or value == 0
              or (value == 1 and (versus is not None and compare == "ratio" or name in _STATED_AT_ONE)))
    return Cond(M(name, step, tuple(sorted(args.items()))), op, value, versus, change_from, compare, premise,
                not stated, 1.0 if name in _FROM_ONE else 0.0)


#: Why Fig. 9's attached followers are not reproduced.
_FIG9_WHY = ("does not hold", "at the paper's fracture distance 2.5 and shear speed 0.1 no bond breaks by default: "
             "under the Jacobi step the longest bond peaks at 2.30 (2.30 on a specimen twice the size too); where "
             "bonds break (the frame at rest: 17), no follower stays with the leaders")
#: Why the claims of a detached piece's return fail: nothing holds the sample.
_UNHELD_WHY = ("underspecified", "what holds the sample away from the pulled leaders (the paper shows leaders on "
               "the right only): with no site held a detached piece has no position to return to (any translation "
               "is at rest under the anchored rule), so the tracked site does not come back within the run (at most "
               "a quarter of its excursion under any reading)")
#: Islands read in the current configuration (Figs. 26-27).
_ISLANDS_AS_GAPS = "'islands' as clusters in the current configuration: apart where a bond's stretch exceeds twice the followers' median"

#: The paper's claims, by catalogue case. Conditions read the words once
#: (e.g. "non linear": more than 2 % of the pull off straight; "small
#: convexity": a bulge over 0.1 length unit, a tenth of the lattice
#: constant; "pronounced": over 1).
CLAIMS: dict[str, tuple[Claim, ...]] = {
    "shear_square": (
        Claim("Fig. 2", "Lateral deformation are non linear",
              (_c("edge_departure", ">", 0.02, step=100),)),
        Claim("Fig. 2", "differences are larger close to the leaders",
              (_c("pe2_near_leaders", ">", 1.0, step=45),)),
    ),
    "shear_honeycomb": (
        Claim("Fig. 3", "A more marked lateral deformation curve can be seen if we use a honey comb lattice",
              (_c("edge_departure", ">", 1.0, step=100, versus="shear_square"),)),
        Claim("Fig. 3", "PE2 contour plot shows that differences between contiguous configurations are larger close to the leaders",
              (_c("pe2_near_leaders", ">", 1.0, step=45),)),
    ),
    "shear_square_poisson": (
        Claim("Figs. 4-6", "the y coordinate of points above this axis decrease, with shear, while below they are increased",
              (_c("dy", "<", 0.0, step=100, label="j=133"), _c("dy", ">", 0.0, step=100, label="j=4")),
              why_not=("underspecified", "da's form and the leader rows: u_y is exactly linear in K, so no K "
                       "flips the sign of j=4's dy (-0.014 at step 100); the bottom row moving instead of the top "
                       "only mirrors the pair, and da's sign form moves j=133 further down (-1.94) while j=4 still "
                       "goes down (-0.017): partly under every variant tried")),
        Claim("Fig. 6", "Note the delay reaction time",
              (_c("first_move", ">", 1.0, label="j=133"),),
              by_construction="a Jacobi step moves a follower k layers from the leaders first at step k, under "
                              "any rule and reading (docs/model.md, 'One time step')"),
    ),
    "shear_square_poisson_2g": (
        Claim("Fig. 8", "a smaller excursion of the Y coordinate can be evaluated than before",
              (_c("excursion", "<", 1.0, step=100, label="j=133", versus="shear_square_poisson"),)),
    ),
    "shear_square_fracture": (
        Claim("Fig. 9", "the leaders bring with them some of the followers",
              (_c("broken", ">", 0, step=114), _c("attached", ">=", 1, step=114),
               _c("attached_fraction", "<", 0.5, step=114)), why_not=_FIG9_WHY),
        Claim("Fig. 9", "After the fracture the particles return back to their equilibrium position",
              (_c("broken", ">", 0, step=114), _c("detached_u", "<", 0.1, step=114)),
              why_not=("underspecified", "how close to its place a returned particle is: by default no bond breaks "
                       "(the longest peaks at 2.30 of the paper's 2.5); with the frame at rest 17 break and the "
                       "detached followers stay 0.11 of the pull off, which the threshold at +50 % (0.15) counts")),
        Claim("Fig. 9", "Pseudoenergy has symmetric behavior, as expected",
              (_c("pe1_asymmetry", "<", 0.1, step=114, about="vertical axis"),),
              (("'symmetric' as the shear's own symmetry, a half-turn about the centre",
                (_c("pe1_asymmetry", "<", 0.1, step=114, about="centre"),)),)),
    ),
    "tensile_square_fracture": (
        Claim("Figs. 10-11", "if no followers remain attached to the leaders they return to their initial position",
              (_c("broken", ">", 0, step=100), _c("attached", "==", 0, step=100),
               _c("return", ">", 0.9, label="j=109")), why_not=_UNHELD_WHY),
        Claim("Figs. 10, 18", "the small convexity of the fracture line (of the square lattice)",
              (_c("broken", ">", 0, step=100), _c("bulge", ">", 0.1, step=100))),
        Claim("Fig. 10", "before fracture ... Higher stress areas are close to the leaders",
              (_c("broken", ">", 0), _c("pe1_peak_place", ">", 0.75, step=BEFORE_BREAK))),
        Claim("Fig. 11", "Note the \"hesitation area\" close to the peak of the curve",
              (_c("broken", ">", 0, step=100), _c("hesitation", ">=", 3, label="j=109"))),
    ),
    "tensile_rect_centred_2g_fracture": (
        Claim("Fig. 12", "Only the central point remains attached to the leaders",
              (_c("broken", ">", 0, step=63), _c("attached", "==", 1, step=63),
               _c("attached_offset", "<=", 0.5, step=63)),
              why_not=("underspecified", "the sample's size and the centred cell's second spacing (b = 1.5 here): "
                       "14 followers stay attached by default (the farthest 10.8 spacings off the centre line), "
                       "none with the frame's or the fracture's readings, all with the leader bonds kept: no reading "
                       "leaves one")),
        Claim("Fig. 13", "after the fracture they return to the original position but there is a transient period",
              (_c("return", ">", 0.9, label="j=214"), _c("reversals", ">=", 1, label="j=214")),
              why_not=("underspecified", "what holds the sample away from the pulled leaders, as for Fig. 10: by "
                       "default j=214 does not come back; held by a frame at rest (or fictitious points at the "
                       "reference) it comes back (return 0.99) but straight, never reversing, so without the "
                       "transient the paper shows")),
    ),
    "tensile_rect_centred_cn5_fracture": (
        Claim("Fig. 14", "much more fluid, allowing detachment of a larger number of particles, as we can see on the right side",
              (_c("broken", ">", 0, step=63),
               _c("attached", ">", 1.0, step=63, versus="tensile_rect_centred_2g_fracture"))),
    ),
    "tensile_hexagonal_fracture": (
        Claim("Fig. 15", "a different number of detached followers that remain close to the leaders",
              (_c("broken", ">", 0, step=80), _c("attached", ">=", 1, step=80),
               _c("attached", "!=", 1.0, step=80, versus="tensile_square_fracture"),
               _c("attached", "!=", 1.0, step=80, versus="tensile_rect_centred_2g_fracture"))),
    ),
    "tensile_oblique_fracture": (
        Claim("Fig. 17", "a fracture starting from the bottom where the attraction of the leaders is lower",
              (_c("broken", ">", 0, step=200), _c("first_break_height", "<", 0.0))),
        Claim("Fig. 17", "It seems to rip a piece of paper",
              (_c("broken", ">", 0), _c("crack_duration", ">=", 10))),
    ),
    "tensile_honeycomb_fracture": (
        Claim("Fig. 18", "a very brittle fracture, quite similar to the square lattice but without the small convexity",
              (_c("broken", ">", 0, step=54), _c("bulge", "|d|<", 0.1, step=54))),
    ),
    "tensile_honeycomb_2g_fracture": (
        Claim("Fig. 19", "the second gradient shows a very pronounced convexity",
              (_c("broken", ">", 0, step=54), _c("bulge", ">", 1.0, step=54),
               _c("bulge", ">", 1.0, step=54, versus="tensile_honeycomb_fracture")),
              why_not=("not tried", "fictitious points that contract or loosen the lattice (s != 1; the paper's "
                       "'neutral position' is read as s = 1) and other honeycomb sample sizes: the crack edge bulges "
                       "between -0.19 and 0.51 under the readings tried, where over 1 is asked")),
    ),
    "astm_square": (
        Claim("Fig. 20", "the sample does not reach a symmetric final configuration ... 10000 time relaxation steps without modification",
              (_c("r", "<", 0.5, step=2500), _c("r", "<", 0.05, step=10150, change_from=2500))),
    ),
    "astm_square_rectangle": (
        Claim("Fig. 21", "if we use a rectangular shape sample it does (the points are equally spaced)",
              (_c("asym", "<", 0.05, step=2500), _c("thirds_spread", "<", 0.1, step=2500)),
              why_not=("does not hold", "a Jacobi relaxation spreads the pull by diffusion, in about (L/a)^2 steps: "
                       "on the paper's 180 units between grips the centre has hardly moved at step 2500 "
                       "(r <= 0.017 under every reading, frame at rest included; the ASTM pair below)")),
    ),
    "astm_square_2g": (
        Claim("Fig. 22", "final configuration is more similar to a symmetric one, in second gradient case",
              (_c("asym", "<", 1.0, step=2500, versus="astm_square"),)),
    ),
    "astm_rect_centred": (
        Claim("Fig. 23", "little quantitative differences in point distribution ... during the classical elongation",
              (_c("axial_profile", "<", 0.05, step=160, versus="astm_square", compare="profile"),)),
        Claim("Fig. 23", "differences ... in the convexity of the propagation front of the deformation (Figure20 and Figure23)",
              (_c("front_bulge", ">", 0.5, step=40, versus="astm_square", compare="difference"),),
              why_not=("underspecified", "how large a 'difference in the convexity' is: the fronts differ by 0.28 "
                       "units, which the threshold at -50 % (0.25) counts")),
    ),
    "astm_rect_centred_cn5": (
        Claim("Fig. 24", "little quantitative differences in point distribution ... during the classical elongation",
              (_c("axial_profile", "<", 0.05, step=160, versus="astm_square", compare="profile"),),
              why_not=("underspecified", "which five neighbours k = 5 keeps (both tie-breaks tried) and the centred "
                       "cell's second spacing: the asymmetric neighbourhood drags the profile 0.15 of the pull off "
                       "the square lattice's")),
    ),
    "astm_honeycomb": (
        Claim("Fig. 25", "little quantitative differences in point distribution ... during the classical elongation",
              (_c("axial_profile", "<", 0.05, step=160, versus="astm_square", compare="profile"),)),
    ),
    "astm_square_poisson": (
        Claim("Fig. 26", "it is possible to see lateral contraction",
              (_c("neck", "<", 0.98, step=2500),)),
        Claim("Fig. 26", "It seems the points cluster to create islands",
              (_c("islands", ">=", 2, step=2500),),
              ((_ISLANDS_AS_GAPS, (_c("islands", ">=", 2, step=2500, stretch=2.0),)),),
              why_not=("does not hold", "the case has no fracture, so no bond parts and the followers stay one "
                       "piece under any rule; read as gaps wider than twice the body's own elongation, both this "
                       "case (77 islands at step 2500) and Fig. 27's (78) show islands")),
    ),
    "astm_square_poisson_2g": (
        Claim("Fig. 27", "(lateral contraction, second gradient)",
              (_c("neck", "<", 0.98, step=2500),)),
        Claim("Fig. 27", "In case of second gradient interaction this [islands] does not occur",
              (_c("islands", "==", 1, step=2500),),
              ((_ISLANDS_AS_GAPS, (_c("islands", "==", 1, step=2500, stretch=2.0),)),),
              by_construction="the case has no fracture: no bond parts, so the followers' intact-bond graph stays "
                              "one piece under any rule and reading"),
    ),
    "astm_rect_centred_cn5_poisson": (
        Claim("Figs. 28-29", "the collapse of the points occurs crossing the central line ... The cross each other",
              (_c("crossed_columns", ">=", 1, step=160), _c("tracked_cross", "==", 1, step=2500, a="j=344", b="j=354")),
              why_not=("underspecified", "the Poisson K and da's form: under the linear da (the default) at "
                       "K = 3e-4 and at twice it the points cross the centre line only after the figure's last step "
                       "(no column crossed at step 160), the tracked pair by step 2500; under da's sign form (a "
                       "variant) 22 columns cross by step 160 and the claim holds")),
        Claim("Fig. 28", "We can obtain also auxetic behavior ... but not interpenetration of the particles",
              (_c("crossed_columns", ">=", 1, step=2500), _c("closest_pair", ">", 0.1, step=2500)),
              why_not=("does not hold", "wherever the points cross the centre line (307 columns at step 2500 by "
                       "default), two particles come within 3e-4 spacings of each other; where they do not cross "
                       "(frame at rest, -x tie-break), none come that close: the crossing is an interpenetration")),
    ),
    "astm_rect_centred_cn5_fracture": (
        Claim("Fig. 30", "the fracture occurs at the top of the profile and not in the central area",
              (_c("broken", ">", 0), _c("first_break_height", ">", 0.5)),
              (("'top' as the grip end of the profile (the first break outside the gauge section)",
                (_c("broken", ">", 0), _c("first_break_in_gauge", "==", 0))),),
              why_not=("underspecified", "what 'the top of the profile' means (both readings shown) and the speed's "
                       "unit ('0.6 step/unit time'): the first bonds break on the centre line")),
    ),
}
#: Claims of the text that no measure here encodes, each with the reason
#: it cannot be measured (said in the report).
NOT_ENCODED = (
    "Fig. 28: 'We can obtain also auxetic behavior (negative Poisson coefficient)': the paper names no case, K or "
    "figure that shows it, and the catalogue's case contracts (its narrowest column at 7 % of its width); the "
    "crossing without interpenetration of the same sentence is encoded",
    "Fig. 15: 'The PE1 plot shows a simple behaviour': 'simple' names no property of the field a measure could test",
    "Fig. 30: 'in second gradient the same sample has a more brittle behavior; ... a speed of 2.5 ... no followers "
    "on the right side': cases the paper ran but shows no figure of; no catalogue case stands for them",
)


def claim_steps(name: str) -> set:
    """Every step the claims of case `name` read (-1: the last; not
    `BEFORE_BREAK`, which a run finds as it goes)."""
    out = set()
    for cl in CLAIMS.get(name, ()):
        for c in cl.every_condition():
            if c.measure.step != BEFORE_BREAK:  # each fracture run keeps the step before its first break
                out.add(c.measure.step)
            if c.change_from is not None:
                out.add(c.change_from)
    return out


def run_length(case: Case) -> int:
    """Steps a run of `case` takes: its own, or the latest step a claim reads."""
    steps = [s for s in claim_steps(case.name) if s >= 0]
    return max([case.steps] + steps)


def references(names) -> list[str]:
    """`names` and every case their claims compare with, in catalogue order."""
    want = set(names)
    grow = True
    while grow:
        grow = False
        for n in list(want):
            for cl in CLAIMS.get(n, ()):
                for c in cl.every_condition():
                    if c.versus and c.versus not in want:
                        want.add(c.versus)
                        grow = True
    return [n for n in CASES if n in want] + [n for n in names if n not in CASES]


#: Cases of ``reproduce --quick``: the shear and tensile families (the
#: ASTM relaxations are the long runs).
QUICK_CASES = (
    "shear_square", "shear_square_poisson", "shear_square_fracture",
    "tensile_square_fracture", "tensile_rect_centred_2g_fracture", "tensile_rect_centred_cn5_fracture",
    "tensile_oblique_fracture", "tensile_honeycomb_fracture", "tensile_honeycomb_2g_fracture",
)


#: Cases of the quick report's reproduction section.
QUICK_REPORT_CASES = ("tensile_square_fracture",)
