"""Readings of the paper: hypotheses about the paper's tool, each a set of
case options applied to every case at once (docs/model.md, "Readings of
the paper"), never a per-case knob."""

from __future__ import annotations

import dataclasses

from ....case import Case, Fracture, LeaderRegion
from ....geometry import Box, Rectangle
from ....pbd import lattice as lat

#: The reading sets tried: the default and one alternative per option.
#: Keys are ``section.field`` of the case (`apply_reading`).
READINGS: dict[str, dict] = {
    "default": {},
    "frame static": {"frame.rule": "static"},
    "frame follows followers": {"frame.rule": "follower"},
    "fictitious reference": {"fracture.fictitious": "reference"},
    "distance squared": {"fracture.distance": "squared"},
    "distance manhattan": {"fracture.distance": "manhattan"},
    "tie -x": {"neighbours.tie": "-x"},
    "leader bonds kept": {"fracture.leader_bonds": False},
    "frame static + fictitious reference": {"frame.rule": "static", "fracture.fictitious": "reference"},
}
_READING_KEYS = {
    "frame.rule": ("frame", "rule"),
    "fracture.fictitious": ("fracture", "fictitious"),
    "fracture.distance": ("fracture", "distance"),
    "neighbours.tie": ("neighbours", "tie"),
    "fracture.leader_bonds": ("fracture", "leader_bonds"),
}


def parse_reading(spec: str) -> tuple[str, dict]:
    """A reading by name (`READINGS`) or as ``key=value,key=value`` with
    keys among `_READING_KEYS` (``true``/``false`` for leader_bonds)."""
    if spec in READINGS:
        return spec, dict(READINGS[spec])
    out = {}
    for part in spec.split(","):
        key, eq, value = part.partition("=")
        key, value = key.strip(), value.strip()
        if not eq or key not in _READING_KEYS:
            raise ValueError(
                f"unknown reading {spec!r}; accepted: one of {', '.join(repr(r) for r in READINGS)} "
                f"or key=value pairs with keys {', '.join(_READING_KEYS)}"
            )
        if key == "fracture.leader_bonds":
            if value not in ("true", "false"):
                raise ValueError(f"reading {key} = {value!r}; accepted: true, false")
            value = value == "true"
        out[key] = value
    apply_reading(_PROBE, out)  # validates the values
    return spec, out


def apply_reading(case: Case, reading: dict) -> Case:
    """`case` under `reading` (a dict of `_READING_KEYS`); fracture options
    leave a case without fracture as it is."""
    for key in reading:
        if key not in _READING_KEYS:
            raise ValueError(f"unknown reading key {key!r}; accepted: {', '.join(_READING_KEYS)}")
    groups: dict[str, dict] = {}
    for key, value in reading.items():
        sec, fld = _READING_KEYS[key]
        groups.setdefault(sec, {})[fld] = value
    kw = {}
    for sec, fields in groups.items():
        cur = getattr(case, sec)
        if cur is None:
            continue  # no fracture: its readings do not apply
        kw[sec] = dataclasses.replace(cur, **fields)
    return dataclasses.replace(case, **kw) if kw else case


def effective_reading(case: Case, reading: dict) -> tuple:
    """The part of `reading` that changes `case`'s model (a hashable key):
    fracture options drop out without fracture, the tie rule where k cuts
    no shell, the frame rule where there is no frame site."""
    keep = []
    for key, value in sorted(reading.items()):
        sec, fld = _READING_KEYS[key]
        cur = getattr(case, sec)
        if cur is None or getattr(cur, fld) == value:
            continue
        if key == "neighbours.tie":
            g = lat.geometry(case.lattice)
            a = lat.neighbour_offsets(g, case.k, case.neighbours.second_shell, case.neighbours.tie)
            b = lat.neighbour_offsets(g, case.k, case.neighbours.second_shell, value)
            same = all(
                {tuple(r) for r in x} == {tuple(r) for r in y}
                for xs, ys in ((a.first, b.first), (a.second, b.second)) for x, y in zip(xs, ys)
            )
            if same:
                continue
        keep.append((key, value))
    return tuple(keep)


def _probe_case():
    """A small case on which `parse_reading` validates a reading's values."""
    return Case(name="probe", description="", shape=Rectangle(2.0, 2.0), leaders=(LeaderRegion("l", Box(xmax=0.5)),),
                fracture=Fracture(1.5))


_PROBE = _probe_case()
