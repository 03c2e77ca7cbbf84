"""Verdicts: each claim's conditions evaluated on the runs of one reading,
and the outcome of `reproduce` (`Reproduction`)."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from .claims import CLAIMS, OPS, Claim, Cond
from .runs import Run
from .shapes import profile_distance

#: Verdicts, best first ("premise failed": the setup the claim speaks of,
#: such as a crack, never happened; "by construction": a claim that holds
#: for any model of this kind, a property of the model and not evidence,
#: counted apart).
VERDICTS = ("reproduced", "partly", "not", "premise failed", "by construction")
#: The factors a chosen threshold's departure (`Cond.scale_from`) is
#: scaled by to show a verdict's sensitivity to it: -50 % and +50 %.
SENSITIVITY = (0.5, 1.5)


def threshold_at(cond: Cond, factor: float) -> float:
    """`cond`'s threshold with its departure from `cond.scale_from` scaled by `factor`."""
    return cond.scale_from + (cond.value - cond.scale_from) * factor


@dataclass(frozen=True)
class Verdict:
    """A claim of case `case` under `reading`: each condition's value,
    whether it holds and what it was compared with; `alternatives`: the
    (meaning, verdict, values) of each other reading of the claim's words."""

    case: str
    reading: str
    claim: Claim
    values: tuple[float, ...]
    holds: tuple[bool, ...]
    rhs: tuple[float, ...] = ()
    alternatives: tuple[tuple[str, str, tuple[float, ...]], ...] = ()

    @property
    def verdict(self) -> str:
        """"premise failed" where a premise fails (the claim's setup, such as
        "some bond broke", never happened); "reproduced" where every
        condition holds; "partly" where some condition about the figure
        holds; "not" where none does; "by construction" where a claim
        true by construction (`Claim.by_construction`) holds."""
        return _as_evidence(self.claim, verdict_of(self.claim.conditions, self.holds))

    def at_threshold(self, i: int, factor: float) -> str:
        """The verdict with condition `i`'s threshold at `threshold_at(cond, factor)`."""
        c = self.claim.conditions[i]
        t = threshold_at(c, factor)
        rhs = self.rhs[i] / c.value * t if (c.versus is not None and c.compare == "ratio") else t
        v = self.values[i]
        h = bool(math.isfinite(v) and math.isfinite(rhs) and OPS[c.op](v, rhs))
        return _as_evidence(self.claim, verdict_of(self.claim.conditions, self.holds[:i] + (h,) + self.holds[i + 1:]))

    def sensitivity(self) -> list[tuple[int, tuple[tuple[float, str], ...]]]:
        """For each chosen threshold (`Cond.chosen`): its index and the
        (threshold, verdict) at each factor of `SENSITIVITY`."""
        return [(i, tuple((threshold_at(c, f), self.at_threshold(i, f)) for f in SENSITIVITY))
                for i, c in enumerate(self.claim.conditions) if c.chosen]

    @property
    def robust(self) -> bool:
        """Whether the verdict stays at every chosen threshold's alternatives."""
        return all(v == self.verdict for _, alts in self.sensitivity() for _, v in alts)


def _as_evidence(claim: Claim, verdict: str) -> str:
    """"by construction" for a claim true by construction that holds; else `verdict`."""
    return "by construction" if claim.by_construction and verdict == "reproduced" else verdict


def verdict_of(conditions, holds) -> str:
    """The verdict of a claim whose `conditions` hold as `holds` says (see
    `Verdict.verdict`): a premise holding never makes a claim partly."""
    if any(c.premise and not h for c, h in zip(conditions, holds)):
        return "premise failed"
    if all(holds):
        return "reproduced"
    return "partly" if any(h for c, h in zip(conditions, holds) if not c.premise) else "not"


def evaluate(cond: Cond, run: Run, runs_same_reading: dict) -> tuple[float, bool, float]:
    """The value of `cond` on `run` (`runs_same_reading`: the other cases'
    runs under the same reading, for `versus`), whether it holds (a value
    that is not finite never holds) and what it was compared with."""
    v = cond.measure.of(run)
    ref = cond.value
    if cond.change_from is not None:
        v0 = dataclasses.replace(cond.measure, step=cond.change_from).of(run)
        v = abs(v - v0) / abs(v0) if v0 else float("nan")
    if cond.versus is not None:
        other = runs_same_reading.get(cond.versus)
        o = cond.measure.of(other) if other is not None else float("nan")
        if cond.compare == "profile":
            v = profile_distance(run, other, cond.measure.step) if other is not None else float("nan")
        elif cond.compare == "relative":
            v = abs(v - o) / abs(o) if o else float("nan")
        elif cond.compare == "difference":
            v = abs(v - o)
        else:
            ref = cond.value * o
    if not (math.isfinite(v) and math.isfinite(ref)):
        return v, False, ref
    return v, bool(OPS[cond.op](v, ref)), ref


def verdicts_for(name: str, reading: str, runs_same_reading: dict) -> list[Verdict]:
    """The verdict of each claim of case `name` under `reading`."""
    run = runs_same_reading[name]
    out = []
    for cl in CLAIMS.get(name, ()):
        vals, holds, rhs = zip(*(evaluate(c, run, runs_same_reading) for c in cl.conditions))
        alts = []
        for meaning, conds in cl.alternatives:
            a_vals, a_holds, _ = zip(*(evaluate(c, run, runs_same_reading) for c in conds))
            alts.append((meaning, verdict_of(conds, a_holds), tuple(a_vals)))
        out.append(Verdict(name, reading, cl, tuple(vals), tuple(holds), tuple(rhs), tuple(alts)))
    return out


@dataclass(frozen=True)
class Reproduction:
    """The outcome of `reproduce`: one `Verdict` per claim and reading;
    `variants`: (variant name, Verdict under the default reading) of each
    claim that reads a case a variant changes (shown, not counted)."""

    verdicts: tuple[Verdict, ...]
    readings: tuple[tuple[str, dict], ...]
    cases: tuple[str, ...]
    thumbnails: dict
    seconds: float
    n_runs: int
    pair: tuple = ()
    cpu_seconds: float = float("nan")
    where: str = ""
    variants: tuple = ()

    def counts(self, reading: str) -> dict:
        """{verdict: number of claims} under `reading`."""
        c = {v: 0 for v in VERDICTS}
        for v in self.verdicts:
            if v.reading == reading:
                c[v.verdict] += 1
        return c

    def cell(self, case: str, reading: str) -> str:
        """The case's verdict under `reading`: its claims' one verdict where
        they agree, "partly" where some claim is reproduced or partly, else
        "not"; a claim true by construction counts only where it is the
        case's only kind of verdict."""
        vs = {v.verdict for v in self.verdicts if v.case == case and v.reading == reading}
        if not vs:
            return "–"
        if len(vs) > 1:
            vs.discard("by construction")
        if len(vs) == 1:
            return vs.pop()
        return "partly" if vs & {"reproduced", "partly"} else "not"

    def by_construction(self) -> list[tuple[str, Claim]]:
        """Claims true by construction (`Claim.by_construction`), in the verdicts' order."""
        return list(dict.fromkeys((v.case, v.claim) for v in self.verdicts if v.claim.by_construction))

    def best_reading(self) -> str:
        """The reading with the most claims reproduced (then partly; the default wins a tie)."""
        return max((r for r, _ in self.readings),
                   key=lambda r: (self.counts(r)["reproduced"], self.counts(r)["partly"], r == "default"))

    def never_reproduced(self) -> list[tuple[str, Claim]]:
        """Claims that no reading reproduces, in case order (not those true
        by construction: they are no evidence either way)."""
        seen, out = {}, []
        for v in self.verdicts:
            seen.setdefault((v.case, v.claim), []).append(v.verdict)
        for (case, claim), vs in seen.items():
            if not {"reproduced", "by construction"} & set(vs):
                out.append((case, claim))
        return out
