"""The measures a claim names (`MEASURES`), each a function of a `Run` and
a step (negative: from the end), and `M`, a measure at a step."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from ....pbd import FOLLOWER, rules
from .runs import Run
from .shapes import (astm_asymmetry, attached_followers, attached_sites, axial_profile, closest_pair, crack_duration,
                     crack_front, crossed_columns, detached_sites, edge_departure, first_break, first_break_in_gauge,
                     follower_islands, front_bulge, hesitation, neck_ratio, pe1_asymmetry, pe1_peak_place,
                     pe2_near_leaders, peak_and_return, reversals, thirds_spread)

def _tracked_index(run: Run, label: str) -> int:
    labels = [t.label for t in run.case.tracked]
    if label not in labels:
        raise ValueError(f"case {run.case.name!r} tracks no site {label!r}; accepted: {', '.join(labels)}")
    return labels.index(label)


def _m_broken(run, step):
    """Broken body-body bonds (unordered pairs): the sample's own cracks,
    not bonds to the frame."""
    nbh = run.model.neighbours
    b = run.broken_at(step) & (np.asarray(nbh.indices) < run.model.n_body)
    return float(np.unique(nbh.pair[b]).size)


def _m_attached(run, step):
    return float(attached_followers(run.model, run.broken_at(step)))


def _m_attached_fraction(run, step):
    n = int(np.count_nonzero(np.asarray(run.model.kind) == FOLLOWER))
    return _m_attached(run, step) / n


def _m_attached_offset(run, step):
    """|y0 - y_c| of the attached followers, largest, in spacings (nan: none)."""
    s = attached_sites(run.model, run.broken_at(step))
    if not len(s):
        return float("nan")
    ref = np.asarray(run.model.reference)[: run.model.n_body]
    yc = 0.5 * (ref[:, 1].min() + ref[:, 1].max())
    return float(np.abs(ref[s, 1] - yc).max() / run.model.geometry.spacing)


def _m_detached_u(run, step):
    s = detached_sites(run.model, run.broken_at(step))
    if not len(s):
        return float("nan")
    x = run.at(step)
    u = np.hypot(*(x[s] - np.asarray(run.model.reference)[s]).T)
    return float(u.mean() / run.pull(step))


def _m_bulge(run, step):
    return crack_front(run.model, run.at(step), run.broken_at(step))[1]


def _m_spread(run, step):
    return crack_front(run.model, run.at(step), run.broken_at(step))[0]


def _comp(run):
    """The coordinate a tracked site's figure plots: y for a rule with a
    lateral coupling (the Poisson rule), x otherwise."""
    return 1 if rules.lookup(run.case.rule).lateral else 0


def _m_return(run, step, label):
    i = _tracked_index(run, label)
    c = _comp(run)
    s = run.step(step)
    series = run.tracked[: s + 1, i, c]
    return peak_and_return(series, series[0])[2]


def _m_reversals(run, step, label):
    i = _tracked_index(run, label)
    c = _comp(run)
    s = run.step(step)
    series = run.tracked[: s + 1, i, c]
    _, k, _ = peak_and_return(series, series[0])
    return float(reversals(series, k, tol=1e-3 * run.model.geometry.spacing))


def _m_hesitation(run, step, label):
    i = _tracked_index(run, label)
    c = _comp(run)
    series = run.tracked[: run.step(step) + 1, i, c]
    return hesitation(series, series[0])


def _m_islands(run, step, stretch=None):
    """Islands of followers (`follower_islands`): by intact bonds, or with
    `stretch` also parted where a bond is that much longer than at rest."""
    return float(follower_islands(run.model, run.broken_at(step), run.at(step) if stretch else None, stretch))


def _m_closest_pair(run, step):
    """The smallest distance between two body sites over the kept steps up
    to `step`, in spacings: whether particles interpenetrate."""
    s = run.step(step)
    return min(closest_pair(run.model, x) for t, x in run.positions.items() if t <= s)


def _m_dy(run, step, label):
    i = _tracked_index(run, label)
    s = run.step(step)
    return float(run.tracked[s, i, 1] - run.tracked[0, i, 1])


def _m_excursion(run, step, label):
    i = _tracked_index(run, label)
    s = run.step(step)
    return float(np.abs(run.tracked[: s + 1, i, 1] - run.tracked[0, i, 1]).max())


def _m_first_move(run, step, label):
    i = _tracked_index(run, label)
    d = np.hypot(*(run.tracked[:, i] - run.tracked[0, i]).T)
    k = np.flatnonzero(d > 1e-12)
    return float(k[0]) if len(k) else float("nan")


def _m_tracked_cross(run, step, a, b):
    """1 if tracked site `a` (below) ends up above `b` at some step."""
    i, j = _tracked_index(run, a), _tracked_index(run, b)
    s = run.step(step)
    return float((run.tracked[: s + 1, i, 1] > run.tracked[: s + 1, j, 1]).any())


MEASURES: dict[str, Callable] = {
    "broken": _m_broken,
    "attached": _m_attached,
    "attached_fraction": _m_attached_fraction,
    "attached_offset": _m_attached_offset,
    "detached_u": _m_detached_u,
    "bulge": _m_bulge,
    "spread": _m_spread,
    "return": _m_return,
    "reversals": _m_reversals,
    "dy": _m_dy,
    "excursion": _m_excursion,
    "first_move": _m_first_move,
    "tracked_cross": _m_tracked_cross,
    "hesitation": _m_hesitation,
    "islands": _m_islands,
    "closest_pair": _m_closest_pair,
    "pe1_asymmetry": lambda run, step, about: pe1_asymmetry(run.model, run.at(step), run.broken_at(step), about),
    "edge_departure": lambda run, step: edge_departure(run.model, run.at(step)) / run.pull(step),
    "pe2_near_leaders": lambda run, step: pe2_near_leaders(run.model, run.at(step - 1), run.at(step)),
    "pe1_peak_place": lambda run, step: pe1_peak_place(run.model, run.at(step), run.broken_at(step)),
    "r": lambda run, step: astm_asymmetry(run.model, run.at(step), run.pull(step)),
    "asym": lambda run, step: abs(astm_asymmetry(run.model, run.at(step), run.pull(step)) - 1.0),
    "thirds_spread": lambda run, step: thirds_spread(run.model, run.at(step)),
    "neck": lambda run, step: neck_ratio(run.model, run.at(step)),
    "axial_profile": lambda run, step: float(np.abs(axial_profile(run.model, run.at(step))).mean() / run.pull(step)),
    "crossed_columns": lambda run, step: float(crossed_columns(run.model, run.at(step))),
    "front_bulge": lambda run, step: front_bulge(run.model, run.at(step), run.pull(step)),
    "first_break_step": lambda run, step: first_break(run.model, run.break_step)[0],
    "first_break_height": lambda run, step: first_break(run.model, run.break_step)[1],
    "first_break_in_gauge": lambda run, step: first_break_in_gauge(run.model, run.break_step),
    "crack_duration": lambda run, step: crack_duration(run.break_step, run.model),
}


@dataclass(frozen=True)
class M:
    """A measure, named in `MEASURES`, at a step (-1: the run's last),
    with keyword arguments (a tracked site's label)."""

    name: str
    step: int = -1
    args: tuple = ()

    def label(self) -> str:
        a = ",".join(str(v) for _, v in self.args)
        at = "end" if self.step == -1 else str(self.step)
        return f"{self.name}({a})@{at}" if a else f"{self.name}@{at}"

    def of(self, run: Run) -> float:
        if not run.finite:
            return float("nan")
        try:
            return float(MEASURES[self.name](run, self.step, **dict(self.args)))
        except (ValueError, FloatingPointError, np.linalg.LinAlgError):
            return float("nan")
