"""The ASTM pair (Figs. 20-21): a stationary asymmetric dog-bone together
with a symmetric, equally spaced rectangle, searched over readings, step
orders, speeds and specimen scales (`PAIR_VARIANTS`)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Optional

from ....catalogue import get_case
from ....geometry import ASTMD638, Box, Rectangle
from .readings import apply_reading
from .runs import simulate, simulate_gauss_seidel
from .shapes import astm_asymmetry, thirds_spread
from .workers import run_jobs

#: Step of the paper's Fig. 20-21 configuration, and the end of the
#: 10 000 relaxation steps it also waited.
PAIR_STEPS = (2500, 10150)


def _scaled_pair(factor: float):
    """astm_square and astm_square_rectangle with the grip width scaled by
    `factor` (30 units: the catalogue's)."""
    dog0, rect0 = get_case("astm_square"), get_case("astm_square_rectangle")
    shape = ASTMD638("I", scale=factor * 30.0 / 19.0)
    g = 0.5 * (shape.dim("L0") - shape.dim("D"))
    L0, W0 = shape.dim("L0"), shape.dim("W0")
    out = []
    for base, sh in ((dog0, shape), (rect0, Rectangle(L0, W0))):
        lead = (dataclasses.replace(base.leaders[0], region=Box(xmax=g)),
                dataclasses.replace(base.leaders[1], region=Box(xmin=L0 - g)))
        out.append(dataclasses.replace(base, shape=sh, leaders=lead, gauge=shape.gauge(), tracked=(),
                                       saved_steps=tuple(s for s in base.saved_steps if s <= base.steps)))
    return tuple(out)


def _slow_pair(speed: float):
    """astm_square and astm_square_rectangle pulled at `speed` per step."""
    out = []
    for n in ("astm_square", "astm_square_rectangle"):
        c = get_case(n)
        lead = (c.leaders[0], dataclasses.replace(c.leaders[1], program=dataclasses.replace(
            c.leaders[1].program, velocity=(speed, 0.0))))
        out.append(dataclasses.replace(c, leaders=lead))
    return tuple(out)


#: The variants tried on the pair: a reading, a step order, a speed or a
#: specimen scale (name -> (reading dict, step order, pair factory)).
PAIR_VARIANTS = {
    "paper (default reading)": ({}, "jacobi", None),
    "frame static": ({"frame.rule": "static"}, "jacobi", None),
    "Gauss-Seidel, sweep from the held grip": ({}, "gs+", None),
    "Gauss-Seidel, sweep from the pulled grip": ({}, "gs-", None),
    "speed 0.25 (pull 37.5)": ({}, "jacobi", lambda: _slow_pair(0.25)),
    "scale 1/2 (grip width 15)": ({}, "jacobi", lambda: _scaled_pair(0.5)),
    "scale 2 (grip width 60)": ({}, "jacobi", lambda: _scaled_pair(2.0)),
}


def _pair_task(job):
    """One run of the pair (a top-level function: it runs in a worker)."""
    key, case, order = job
    # the rectangle's claim reads step 2500 only; the dog-bone's also the end of 10 000 relaxation steps
    until = PAIR_STEPS[0] if key[1] == "rect" else PAIR_STEPS[-1]
    keep = {s for s in case.saved_steps if s <= until} | {s for s in PAIR_STEPS if s <= until}
    if order == "jacobi":
        run = simulate(case, until, keep)
    else:
        run = simulate_gauss_seidel(case, until, keep, reverse=order == "gs-")
    return key, run


@dataclass(frozen=True)
class PairRow:
    """One variant of the ASTM pair: the dog-bone's r at step 2500 and its
    relative change to step 10 150, the rectangle's r at 2500 and the
    spread of its thirds' strains."""

    variant: str
    r_dog: float
    r_dog_late: float
    r_rect: float
    thirds_rect: float

    @property
    def change(self) -> float:
        """|r(10 150) - r(2500)| / |r(2500)| of the dog-bone."""
        return abs(self.r_dog_late - self.r_dog) / abs(self.r_dog) if self.r_dog else float("nan")

    @property
    def dog_reproduced(self) -> bool:
        """Fig. 20: asymmetric (r < 0.5) and stationary (change < 5 %)."""
        return self.r_dog < 0.5 and self.change < 0.05

    @property
    def rect_reproduced(self) -> bool:
        """Fig. 21: symmetric (|r - 1| < 0.05), equally spaced (thirds within 10 %)."""
        return abs(self.r_rect - 1) < 0.05 and self.thirds_rect < 0.1


def pair_jobs(variants=None) -> list[tuple]:
    """The jobs (`workers.run_jobs`) of the pair's runs, keyed (variant, "dog" | "rect")."""
    names = list(PAIR_VARIANTS) if variants is None else list(variants)
    out = []
    for v in names:
        rdict, order, make = PAIR_VARIANTS[v]
        pair = make() if make is not None else (get_case("astm_square"), get_case("astm_square_rectangle"))
        for which, c in zip(("dog", "rect"), pair):
            out.append((_pair_task, ((v, which), apply_reading(c, rdict), order)))
    return out


def pair_rows(runs: dict, variants) -> list[PairRow]:
    """The rows of the pair search from its runs {(variant, "dog" | "rect"): Run}."""
    rows = []
    s0, s1 = PAIR_STEPS
    for v in variants:
        dog, rect = runs[(v, "dog")], runs[(v, "rect")]
        rows.append(PairRow(
            v,
            astm_asymmetry(dog.model, dog.at(s0), dog.pull(s0)),
            astm_asymmetry(dog.model, dog.at(s1), dog.pull(s1)),
            astm_asymmetry(rect.model, rect.at(s0), rect.pull(s0)),
            thirds_spread(rect.model, rect.at(s0)),
        ))
    return rows


def astm_pair(variants=None, *, jobs: Optional[int] = None, progress: bool = True) -> list[PairRow]:
    """Search the variants of `PAIR_VARIANTS` for a stationary asymmetric
    dog-bone together with a symmetric rectangle (Figs. 20-21)."""
    names = list(PAIR_VARIANTS) if variants is None else list(variants)
    runs = run_jobs(pair_jobs(names), jobs, progress=progress, desc="ASTM pair")
    return pair_rows(runs, names)
