"""The case file's keys: which tables a case file has, which keys each
holds and what each key accepts.

The keys of every table are the fields of the dataclass it builds
(`SECTIONS`, `SHAPES`): a field added to one of them is a case-file key,
read with the check its type annotation implies and then validated by the
dataclass itself. The table of sharpened checks below only narrows the
check and the wording of "what is accepted" for some fields; it names
fields, never adds keys (`unknown_checks` lists any that name no field).

A check maps a value as read from TOML to the value the dataclass takes,
or to `MISSING` where it refuses it. `pbd_vs_fem.casefile` reads a table
with `key_checks`, `keys` and `required_keys`, and writes one back over the
same keys.
"""

from __future__ import annotations

import dataclasses
import math
import typing
from typing import Any, Callable, NamedTuple

from .case import (
    CONSTRAINTS,
    DISTANCES,
    FEM_MODELS,
    FEM_ORDERS,
    FICTITIOUS,
    FIGURE_FIELDS,
    FRAME_RULES,
    K_SCALINGS,
    LATTICES,
    PLANES,
    RELAXATION_METHODS,
    RULES,
    TIES,
    Case,
    FEMSettings,
    Fracture,
    Frame,
    LeaderRegion,
    Lattice,
    Neighbours,
    Program,
    Relaxation,
    Rule,
    Tracked,
)
from .geometry import ASTM_D638, ASTMD638, Box, Polygon, Rectangle

#: What a check returns for a value it refuses, and what a reader shows
#: as "(missing)" for a key a table lacks.
MISSING = object()


# --------------------------------------------------------------- checks ---
def _number(v):
    if isinstance(v, bool) or not isinstance(v, (int, float)) or math.isnan(v):
        return MISSING
    return float(v)


def _finite(v):
    v = _number(v)
    return v if v is not MISSING and math.isfinite(v) else MISSING


def _positive(v):
    v = _finite(v)
    return v if v is not MISSING and v > 0 else MISSING


def _nonneg(v):
    v = _finite(v)
    return v if v is not MISSING and v >= 0 else MISSING


def _int_min(lo):
    def check(v):
        if isinstance(v, bool) or not isinstance(v, int) or v < lo:
            return MISSING
        return v

    return check


def _int_any(v):
    return v if isinstance(v, int) and not isinstance(v, bool) else MISSING


def _choice(options):
    def check(v):
        return v if isinstance(v, str) and v in options else MISSING

    return check


def _string(v):
    return v if isinstance(v, str) else MISSING


def _boolean(v):
    return v if isinstance(v, bool) else MISSING


def _open_interval(lo, hi):
    def check(v):
        v = _number(v)
        return v if v is not MISSING and lo < v < hi else MISSING

    return check


def _pair(v):
    if not isinstance(v, list) or len(v) != 2:
        return MISSING
    a, b = _finite(v[0]), _finite(v[1])
    return MISSING if MISSING in (a, b) else (a, b)


def _numbers_tuple(v):
    return tuple(v) if isinstance(v, list) and all(_finite(x) is not MISSING for x in v) else MISSING


def _steps_list(v):
    if not isinstance(v, list) or not all(isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in v):
        return MISSING
    return tuple(v)


def _rows3(v):
    if not isinstance(v, list) or not v:
        return MISSING
    rows = []
    for r in v:
        if not isinstance(r, list) or len(r) != 3:
            return MISSING
        r = tuple(_finite(c) for c in r)
        if MISSING in r:
            return MISSING
        rows.append(r)
    if rows[0][0] < 0 or any(b[0] <= a[0] for a, b in zip(rows, rows[1:])):
        return MISSING
    return tuple(rows)


def _vertices(v):
    if not isinstance(v, list) or len(v) < 3:
        return MISSING
    out = [_pair(p) for p in v]
    return MISSING if any(p is MISSING for p in out) else tuple(out)


def _order(v):
    return v if v in FEM_ORDERS and not isinstance(v, bool) else MISSING


def _choices(options) -> tuple[Callable, str]:
    return _choice(options), " | ".join(options)


# --------------------------------------------------------------- tables ---
#: section name -> the dataclass whose fields are its keys ("" the top level)
SECTIONS: dict[str, type] = {
    "": Case,
    "lattice": Lattice,
    "neighbours": Neighbours,
    "rule": Rule,
    "leaders": LeaderRegion,
    "program": Program,  # flattened into each [[leaders]] table
    "fracture": Fracture,
    "tracked": Tracked,
    "fem": FEMSettings,
    "frame": Frame,
    "relaxation": Relaxation,
    "box": Box,  # leaders[i].region, gauge
}
#: shape.kind -> the shape class whose fields are the [shape] keys
SHAPES: dict[str, type] = {"rectangle": Rectangle, "astm": ASTMD638, "polygon": Polygon}
#: Case field -> the section of the table it is read from (the other
#: fields are scalars of the top level)
TABLES: dict[str, str] = {
    "shape": "shape", "lattice": "lattice", "neighbours": "neighbours", "rule": "rule", "leaders": "leaders",
    "fracture": "fracture", "tracked": "tracked", "gauge": "box", "fem": "fem", "frame": "frame",
    "relaxation": "relaxation",
}
#: keys a file must give although the dataclass has a default, and fields a
#: file may leave out although the dataclass has none (filled in by the reader)
_REQUIRED = {("", "leaders"), ("astm", "scale"), ("polygon", "vertices")}
_FILLED = {("", "description"), ("leaders", "name"), ("leaders", "program"), ("tracked", "label")}

_CHECKS: dict[tuple[str, str], tuple[Callable, str]] = {
    ("", "steps"): (_int_min(0), "an integer >= 0"),
    ("", "saved_steps"): (_steps_list, "a list of integers >= 0"),
    ("", "figure_field"): _choices(FIGURE_FIELDS),
    ("", "relax_tol"): (_positive, "a number > 0"),
    ("rectangle", "width"): (_positive, "a number > 0"),
    ("rectangle", "height"): (_positive, "a number > 0"),
    ("astm", "type"): _choices(tuple(ASTM_D638)),
    ("astm", "scale"): (_positive, "a number > 0 (lattice units per mm)"),
    ("polygon", "vertices"): (_vertices, "a list of at least 3 [x, y] pairs"),
    ("lattice", "kind"): _choices(LATTICES),
    ("lattice", "a"): (_positive, "a spacing > 0"),
    ("lattice", "b"): (_positive, "a spacing > 0"),
    ("lattice", "angle"): (_open_interval(0, 180), "an angle in (0, 180) degrees"),
    ("lattice", "rotation"): (_finite, "an angle in degrees (anticlockwise)"),
    ("neighbours", "k"): (_int_min(1), "an integer >= 1"),
    ("neighbours", "tie"): _choices(TIES),
    ("frame", "rule"): _choices(FRAME_RULES),
    ("relaxation", "method"): _choices(RELAXATION_METHODS),
    ("relaxation", "delay"): (_int_min(0), "an integer >= 0"),
    ("relaxation", "tol"): (_positive, "a number > 0 (RMS distance over the pull)"),
    ("rule", "name"): _choices(RULES),
    ("rule", "plane"): _choices(PLANES),
    ("rule", "K_scaling"): _choices(K_SCALINGS),
    ("leaders", "release_step"): (_int_min(1), "an integer >= 1"),
    ("leaders", "constrain"): (_choice(CONSTRAINTS), " | ".join(map(repr, CONSTRAINTS))),
    ("program", "velocity"): (_pair, "[vx, vy] (units per step)"),
    ("program", "ramp_steps"): (_int_min(0), "an integer >= 0"),
    ("program", "table"): (_rows3, "rows of [step, ux, uy] with steps >= 0 increasing"),
    ("fracture", "first_shell"): (_positive, "a threshold > 0"),
    ("fracture", "second_shell"): (_positive, "a threshold > 0"),
    ("fracture", "s"): (_nonneg, "a number >= 0"),
    ("fracture", "fictitious"): _choices(FICTITIOUS),
    ("fracture", "distance"): _choices(DISTANCES),
    ("tracked", "x"): (_finite, "a number"),
    ("tracked", "y"): (_finite, "a number"),
    ("fem", "model"): _choices(FEM_MODELS),
    ("fem", "nu"): (_open_interval(-1, 1), "a Poisson ratio in (-1, 1)"),
    ("fem", "plane"): _choices(PLANES),
    ("fem", "order"): (_order, " | ".join(map(str, FEM_ORDERS))),
    ("fem", "h"): (_positive, "a mesh size > 0"),
    **{("box", k): (_number, "a number (inf allowed)") for k in ("xmin", "xmax", "ymin", "ymax")},
}


def _from_hint(hint) -> tuple[Callable, str]:
    """The check a field's type annotation implies (Optional[X]: X's)."""
    args = [a for a in typing.get_args(hint) if a is not type(None)]
    if typing.get_origin(hint) is typing.Union and len(args) == 1:
        hint = args[0]
    if hint is bool:
        return _boolean, "true | false"
    if hint is int:
        return _int_any, "an integer"
    if hint is float:
        return _finite, "a finite number"
    if hint is str:
        return _string, "a string"
    if typing.get_origin(hint) is tuple:
        return _numbers_tuple, "a list of numbers"
    return (lambda v: v), "a value of the right type"


class KeyCheck(NamedTuple):
    """How one key is read: `check` (value -> value or `MISSING`), the
    `accepted` values in words, and whether the dataclass has a default."""

    check: Callable[[Any], Any]
    accepted: str
    has_default: bool


def key_checks(name: str) -> dict[str, KeyCheck]:
    """field name -> its `KeyCheck`, for section or shape kind `name`."""
    cls = SHAPES[name] if name in SHAPES else SECTIONS[name]
    hints = typing.get_type_hints(cls)
    out = {}
    for f in dataclasses.fields(cls):
        if not f.init:
            continue
        check, accepted = _CHECKS.get((name, f.name)) or _from_hint(hints[f.name])
        has_default = f.default is not dataclasses.MISSING or f.default_factory is not dataclasses.MISSING
        out[f.name] = KeyCheck(check, accepted, has_default)
    return out


def unknown_checks() -> list[tuple[str, str]]:
    """Sharpened checks that name no field (a renamed field left behind)."""
    return [(s, k) for s, k in _CHECKS if k not in key_checks(s)]


def keys(name: str) -> tuple[str, ...]:
    """The keys of a table: its class's fields, flattened and filled as the reader does."""
    if name == "leaders":
        return tuple(k for k in key_checks("leaders") if k != "program") + tuple(key_checks("program"))
    if name in SHAPES:
        return ("kind", *key_checks(name))
    return tuple(key_checks(name))


def required_keys(name: str) -> tuple[str, ...]:
    """The keys a table of section or shape kind `name` must give."""
    return tuple(k for k, kc in key_checks(name).items()
                 if (not kc.has_default and (name, k) not in _FILLED) or (name, k) in _REQUIRED)
