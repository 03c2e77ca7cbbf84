"""Case files: a `Case` as TOML and back, validated at load.

The schema (every key optional unless marked required)::

    name = "my_case"                 # required
    description = "..."
    steps = 150                      # PBD steps, >= 0
    saved_steps = [1, 40, 150]       # each in 0..steps
    figure_field = "pe1"             # pe1 | pe2
    relax_tol = 1e-6                 # stop once max PE2 < tol after loading (a residual:
                                     # [relaxation] tol bounds the distance to the fixed point)

    [shape]                          # required
    kind = "rectangle"               # rectangle | astm | polygon
    width = 20.0                     # rectangle
    height = 20.0
    # type = "I"; scale = 1.58       # astm: Type I | IV | V, lattice units per mm
    # vertices = [[0, 0], [10, 0], [0, 10]]   # polygon

    [lattice]
    kind = "square"   # square | rectangular | centred_rectangular | oblique | hexagonal | honeycomb
    a = 1.0
    b = 1.5           # rectangular, centred_rectangular, oblique
    angle = 75.0      # oblique, degrees
    rotation = 0.0    # degrees, anticlockwise: the whole lattice turned before clipping

    [neighbours]
    k = 4             # default: the coordination number
    second_shell = false
    tie = "+x"        # +x | -x: polar angle origin where k cuts a shell

    [rule]
    name = "barycentre"   # barycentre | distance_weighted | poisson | elastic
    K = 0.0               # poisson only
    K_scaling = "none"    # poisson only: none | a2 (the rule uses K a², K given at a = 1)
    anchored = true       # false: the paper's literal vote (not elastic)
    # nu = 0.3            # elastic only: -1 < nu <= 0.5 (stress), < 0.5 (strain)
    # plane = "stress"    # elastic only: stress | strain
    # damping = 0.6       # elastic only: relaxation factor in (0, 2)
    # model = "linear"    # elastic only: linear | neo-hookean (finite strain)

    [[leaders]]           # at least one
    name = "right"
    region = { xmin = 19.5 }          # a box: xmin, xmax, ymin, ymax
    velocity = [0.5, 0.0]             # units per step ...
    ramp_steps = 150                  # ... for this many steps, then rest
    # table = [[0, 0, 0], [10, 1, 0]] # or rows of [step, ux, uy]
    # release_step = 100              # becomes a follower from this step
    # constrain = "x"                 # roller grip: prescribe u_x only ("xy" default, "x", "y")

    [fracture]
    first_shell = 6.0
    second_shell = 6.0    # needs neighbours.second_shell
    s = 1.0               # fictitious point placement factor
    fictitious = "neutral"   # neutral: x_j(t-1) + s e_jk | reference: x0_j + s e_jk
    distance = "euclidean"   # euclidean | squared | manhattan (compared with the threshold)
    leader_bonds = true      # false: bonds to a leader never break

    [frame]
    rule = "copy"         # copy: move with the nearest body site(s) | static: stay at rest
                          # | follower: move with the nearest follower(s), never a leader

    [relaxation]
    method = "jacobi"     # jacobi (the paper's steps) | chebyshev (semi-iteration once the leaders stop)
    delay = 0             # chebyshev: plain steps after the leaders' last move before it starts
    # tol = 1e-3          # stop once the distance to the fixed point (RMS / pull) is below it

    [[tracked]]
    label = "j=109"
    x = 10.0
    y = 10.0

    [gauge]               # default: the shape's gauge section
    xmin = 5.0
    xmax = 15.0

    [fem]
    model = "linear"      # linear | neo-hookean
    nu = 0.3              # in (-1, 1)
    plane = "stress"      # stress | strain
    order = 2             # 1 | 2
    h = 1.0               # mesh size

The keys of each table are the fields of the `pbd_vs_fem.case` dataclass
it builds (`SECTIONS`, `SHAPES`), so a field added there is a key here.
Every error in a file is collected and reported at once, each on one line
naming the file, the key, the value and what is accepted; the checks that
need the lattice sites (`pbd.model.site_errors`, which the command line
runs on the case read here) are made even when the schema checks fail, on
a stand-in case (`CaseFileError.stand_in`).
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import tomllib
from pathlib import Path
import typing
from typing import Any, Callable

import tomli_w

from .case import (
    CONSTRAINTS,
    DISTANCES,
    FEM_MODELS,
    FICTITIOUS,
    FRAME_RULES,
    TIES,
    FIGURE_FIELDS,
    LATTICES,
    K_SCALINGS,
    PLANES,
    RELAXATION_METHODS,
    RULES,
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
from .catalogue import get_case
from .geometry import ASTM_D638, ASTMD638, Box, Polygon, Rectangle


class CaseFileError(ValueError):
    """Every problem found in a case file, one line each.

    `stand_in` is the case as read with each table in error replaced by its
    defaults, where the shape and every leader region were read (the keys
    the site checks examine); None otherwise. `keys` are the case-file keys
    of the errors, so a site check under one of them is not said twice.
    """

    def __init__(self, errors: list[str], stand_in: Case | None = None, keys: frozenset = frozenset()):
        self.errors = list(errors)
        self.stand_in = stand_in
        self.keys = keys
        super().__init__("\n".join(self.errors))


_MISSING = object()


# --------------------------------------------------------------- checks ---
class _Checker:
    """Collects errors while reading a nested TOML table."""

    def __init__(self, source: str):
        self.source = source
        self.errors: list[str] = []

    def error(self, key: str, value: Any, accepted: str) -> None:
        shown = "(missing)" if value is _MISSING else repr(value)
        self.errors.append(f"{self.source}: {key} = {shown}: expected {accepted}")

    def table(self, data: Any, key: str, allowed: tuple[str, ...], required: tuple[str, ...] = ()) -> dict:
        if not isinstance(data, dict):
            self.error(key or "(top level)", data, "a table")
            return {}
        for k in data:
            if k not in allowed:
                near = difflib.get_close_matches(k, allowed, n=1)
                hint = f"did you mean {near[0]!r}? " if near else ""
                self.errors.append(
                    f"{self.source}: {_join(key, k)}: unknown key; {hint}accepted: {', '.join(allowed)}"
                )
        for k in required:
            if k not in data:
                self.error(_join(key, k), _MISSING, "a value (required key)")
        return data

    def get(self, data: dict, key: str, name: str, check: Callable[[Any], Any], accepted: str, default=_MISSING):
        if name not in data:
            return default
        v = data[name]
        try:
            out = check(v)
        except (TypeError, ValueError):
            out = _MISSING
        if out is _MISSING:
            self.error(_join(key, name), v, accepted)
            return default
        return out


def _join(key: str, name) -> str:
    if isinstance(name, int):
        return f"{key}[{name}]"
    return f"{key}.{name}" if key else str(name)


def _number(v):
    if isinstance(v, bool) or not isinstance(v, (int, float)) or math.isnan(v):
        return _MISSING
    return float(v)


def _finite(v):
    v = _number(v)
    return v if v is not _MISSING and math.isfinite(v) else _MISSING


def _positive(v):
    v = _finite(v)
    return v if v is not _MISSING and v > 0 else _MISSING


def _nonneg(v):
    v = _finite(v)
    return v if v is not _MISSING and v >= 0 else _MISSING


def _int_min(lo):
    def check(v):
        if isinstance(v, bool) or not isinstance(v, int) or v < lo:
            return _MISSING
        return v

    return check


def _choice(options):
    def check(v):
        return v if isinstance(v, str) and v in options else _MISSING

    return check


def _constraint(v):
    return v if isinstance(v, str) and v in CONSTRAINTS else _MISSING


def _string(v):
    return v if isinstance(v, str) else _MISSING


def _boolean(v):
    return v if isinstance(v, bool) else _MISSING


def _open_interval(lo, hi):
    def check(v):
        v = _number(v)
        return v if v is not _MISSING and lo < v < hi else _MISSING

    return check


def _pair(v):
    if not isinstance(v, list) or len(v) != 2:
        return _MISSING
    a, b = _finite(v[0]), _finite(v[1])
    return _MISSING if _MISSING in (a, b) else (a, b)


def _steps_list(v):
    if not isinstance(v, list) or not all(isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in v):
        return _MISSING
    return tuple(v)


def _rows3(v):
    if not isinstance(v, list) or not v:
        return _MISSING
    rows = []
    for r in v:
        if not isinstance(r, list) or len(r) != 3:
            return _MISSING
        r = tuple(_finite(c) for c in r)
        if _MISSING in r:
            return _MISSING
        rows.append(r)
    if rows[0][0] < 0 or any(b[0] <= a[0] for a, b in zip(rows, rows[1:])):
        return _MISSING
    return tuple(rows)


def _vertices(v):
    if not isinstance(v, list) or len(v) < 3:
        return _MISSING
    out = [_pair(p) for p in v]
    return _MISSING if any(p is _MISSING for p in out) else tuple(out)


# --------------------------------------------------------------- schema ---
# The keys of every table are the fields of the dataclass it builds
# (`SECTIONS`, `SHAPES`): a field added to one of them is a case-file key,
# read with the check its type annotation implies and then validated by the
# dataclass itself. `_CHECKS` only sharpens the check and the wording of
# "what is accepted" for some fields; it names fields, never adds keys.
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
#: Case fields read from a table of their own (the rest are scalars of the top level)
_TABLES = {"shape": "shape", "lattice": "lattice", "neighbours": "neighbours", "rule": "rule", "leaders": "leaders",
           "fracture": "fracture", "tracked": "tracked", "gauge": "box", "fem": "fem", "frame": "frame",
           "relaxation": "relaxation"}
#: keys a file must give although the dataclass has a default, and fields a
#: file may leave out although the dataclass has none (filled in by the reader)
_REQUIRED = {("", "leaders"), ("astm", "scale"), ("polygon", "vertices")}
_FILLED = {("", "description"), ("leaders", "name"), ("leaders", "program"), ("tracked", "label")}


def _choices(options) -> tuple[Callable, str]:
    return _choice(options), " | ".join(options)


def _rule_names(v):
    return _choice(RULES)(v)


def _order(v):
    return v if v in (1, 2) and not isinstance(v, bool) else _MISSING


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
    ("rule", "name"): (_rule_names, None),  # the registry's names, read when used
    ("rule", "plane"): _choices(PLANES),
    ("rule", "K_scaling"): _choices(K_SCALINGS),
    ("leaders", "release_step"): (_int_min(1), "an integer >= 1"),
    ("leaders", "constrain"): (_constraint, " | ".join(map(repr, CONSTRAINTS))),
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
    ("fem", "order"): (_order, "1 | 2"),
    ("fem", "h"): (_positive, "a mesh size > 0"),
    **{("box", k): (_number, "a number (inf allowed)") for k in ("xmin", "xmax", "ymin", "ymax")},
}


def _int_any(v):
    return v if isinstance(v, int) and not isinstance(v, bool) else _MISSING


def _numbers_tuple(v):
    return tuple(v) if isinstance(v, list) and all(_finite(x) is not _MISSING for x in v) else _MISSING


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


def _section(name: str, cls: type) -> dict:
    """field name -> (check, accepted, has a default) for one section."""
    hints = typing.get_type_hints(cls)
    out = {}
    for f in dataclasses.fields(cls):
        if not f.init:
            continue
        check, accepted = _CHECKS.get((name, f.name)) or _from_hint(hints[f.name])
        has_default = f.default is not dataclasses.MISSING or f.default_factory is not dataclasses.MISSING
        out[f.name] = (check, accepted, has_default)
    return out


def _schema(name: str) -> dict:
    cls = SHAPES[name] if name in SHAPES else SECTIONS[name]
    return _section(name, cls)


def _unknown_checks() -> list[tuple[str, str]]:
    """`_CHECKS` entries that name no field (a renamed field left behind)."""
    return [(s, k) for s, k in _CHECKS if k not in _schema(s)]


def _keys(name: str) -> tuple[str, ...]:
    """The keys of a table: its class's fields, flattened and filled as the reader does."""
    if name == "leaders":
        return tuple(k for k in _schema("leaders") if k != "program") + tuple(_schema("program"))
    if name in SHAPES:
        return ("kind", *_schema(name))
    return tuple(_schema(name))


def _required(name: str) -> tuple[str, ...]:
    sch = _schema(name)
    return tuple(k for k, (_, _, dflt) in sch.items() if (not dflt and (name, k) not in _FILLED)
                 or (name, k) in _REQUIRED)


def _accepted(name: str, key: str, text) -> str:
    return " | ".join(RULES) if text is None and (name, key) == ("rule", "name") else text


def _read_fields(c: _Checker, t: dict, key: str, name: str, skip=()) -> dict | None:
    """The checked values of the keys present in table `t` (None if one is bad)."""
    out, bad = {}, False
    for k, (check, accepted, _) in _schema(name).items():
        if k in skip or k not in t:
            continue
        v = c.get(t, key, k, check, _accepted(name, k, accepted))
        if v is _MISSING:
            bad = True
        else:
            out[k] = v
    return None if bad else out


def _read_table(c: _Checker, data, key: str, name: str, required=None):
    """Read table `data` at `key` as section `name`; the dataclass, or None."""
    t = c.table(data, key, _keys(name), required=_required(name) if required is None else required)
    kw = _read_fields(c, t, key, name)
    return None if kw is None else _make(c, key, data, SECTIONS[name], **kw)


def _read_box(c: _Checker, data, key: str):
    t = c.table(data, key, _keys("box"))
    kw = {k: v for k, v in (_read_fields(c, t, key, "box") or {}).items()}
    try:
        return Box(**kw)
    except ValueError as e:
        c.error(key, data, f"a non-empty box ({e})")
        return None


def _make(c: _Checker, key: str, value, factory, **kw):
    """Build a dataclass, turning its own ValueError into a keyed error."""
    try:
        return factory(**kw)
    except ValueError as e:
        c.errors.append(f"{c.source}: {key}: {e}")
        return None


# -------------------------------------------------------------- reading ---
def case_from_dict(data: dict, source: str = "<case>") -> Case:
    """Validate a case table (as read from TOML) and build the `Case`.

    Raises `CaseFileError` listing every problem found.
    """
    c = _Checker(source)
    top = c.table(data, "", _keys(""), required=_required(""))
    scalars = _read_fields(c, top, "", "", skip=tuple(_TABLES)) or {}
    kw: dict[str, Any] = {"description": "", **scalars}
    steps = kw.get("steps", Case.__dataclass_fields__["steps"].default)
    if "saved_steps" in kw and isinstance(steps, int) and any(s > steps for s in kw["saved_steps"]):
        c.error("saved_steps", list(kw["saved_steps"]), f"steps within 0..{steps} (the run's steps)")
        del kw["saved_steps"]

    # shape
    shape = None
    if "shape" in top:
        st = top["shape"]
        kind = st.get("kind", _MISSING) if isinstance(st, dict) else _MISSING
        if kind in SHAPES:
            t = c.table(st, "shape", _keys(kind), required=_required(kind))
            skw = _read_fields(c, t, "shape", kind)
            if skw is not None and all(k in skw for k in _required(kind)):
                where = "shape.vertices" if kind == "polygon" else "shape"
                shape = _make(c, where, st, SHAPES[kind], **skw)
        else:
            c.error("shape.kind", kind, " | ".join(SHAPES))
    kw["shape"] = shape

    for name in ("lattice", "neighbours", "frame", "rule", "fem", "relaxation"):
        kw[name] = _read_table(c, top.get(name, {}), name, name)

    # leaders: the LeaderRegion's keys and its Program's, in one table
    leaders = []
    lead = top.get("leaders", [])
    if not isinstance(lead, list) or not lead:
        if "leaders" in top:
            c.error("leaders", lead, "an array of [[leaders]] tables (at least one)")
    else:
        for i, ld in enumerate(lead):
            key = f"leaders[{i}]"
            t = c.table(ld, key, _keys("leaders"), required=_required("leaders"))
            if not t:
                continue
            region = _read_box(c, t["region"], f"{key}.region") if "region" in t else None
            pkw = _read_fields(c, t, key, "program")
            if pkw is not None and "table" in pkw and ("velocity" in t or "ramp_steps" in t):
                c.errors.append(f"{source}: {key}: give either velocity/ramp_steps or table, not both")
                pkw = None
            lkw = _read_fields(c, t, key, "leaders", skip=("region", "program"))
            rel = (lkw or {}).get("release_step")
            if rel is not None and isinstance(steps, int) and rel > steps:
                c.error(f"{key}.release_step", rel, f"a step within 1..{steps}")
                lkw = None
            if region is not None and pkw is not None and lkw is not None:
                prog = _make(c, key, t, Program, **pkw)
                if prog is not None:
                    lkw.setdefault("name", f"leaders {i}")
                    ld_ = _make(c, key, t, LeaderRegion, region=region, program=prog, **lkw)
                    if ld_ is not None:
                        leaders.append(ld_)
    kw["leaders"] = tuple(leaders)

    kw["fracture"] = None
    if "fracture" in top:
        ft = c.table(top["fracture"], "fracture", _keys("fracture"), required=_required("fracture"))
        fkw = _read_fields(c, ft, "fracture", "fracture")
        if fkw is not None and fkw.get("second_shell") is not None and not (kw["neighbours"] and kw["neighbours"].second_shell):
            c.error("fracture.second_shell", fkw["second_shell"], "no value unless neighbours.second_shell = true")
        elif fkw is not None and all(k in fkw for k in _required("fracture")):
            kw["fracture"] = _make(c, "fracture", ft, Fracture, **fkw)

    tracked = []
    tr = top.get("tracked", [])
    if not isinstance(tr, list):
        c.error("tracked", tr, "an array of [[tracked]] tables")
        tr = []
    for i, tt in enumerate(tr):
        key = f"tracked[{i}]"
        t = c.table(tt, key, _keys("tracked"), required=_required("tracked"))
        tkw = _read_fields(c, t, key, "tracked")
        if tkw is not None and all(k in tkw for k in _required("tracked")):
            tkw.setdefault("label", f"site {i + 1}")
            one = _make(c, key, t, Tracked, **tkw)
            if one is not None:
                tracked.append(one)
    kw["tracked"] = tuple(tracked)

    kw["gauge"] = _read_box(c, top["gauge"], "gauge") if "gauge" in top else None

    if c.errors:
        n_leaders = len(lead) if isinstance(lead, list) else -1
        raise CaseFileError(c.errors, _stand_in(kw, n_leaders, len(tr)), _error_keys(c.errors, source))
    if any(kw[k] is None for k in ("shape", "lattice", "neighbours", "frame", "rule", "fem", "relaxation")) or "name" not in kw:
        raise CaseFileError(c.errors or [f"{source}: incomplete case"])
    try:
        return Case(**kw)
    except ValueError as e:
        raise CaseFileError([f"{source}: {e}"]) from None


def _stand_in(kw: dict, n_leaders: int, n_tracked: int) -> Case | None:
    """The case read, each table in error at its defaults, for the site
    checks: None unless the shape, every leader region and every tracked
    point were read."""
    if kw.get("shape") is None or len(kw["leaders"]) != n_leaders or len(kw["tracked"]) != n_tracked:
        return None
    kw = {"name": "stand-in", **kw}
    for name in ("lattice", "neighbours", "frame", "rule", "fem", "relaxation"):
        if kw[name] is None:
            kw[name] = SECTIONS[name]()
    try:
        return Case(**kw)
    except (TypeError, ValueError):
        return None


def _error_keys(errors: list[str], source: str) -> frozenset:
    """The case-file keys (``lattice.kind``, ``leaders[1]``) the errors name."""
    keys = set()
    for line in errors:
        key = line[len(source) + 2:].split(" = ", 1)[0].split(": ", 1)[0]
        keys.update({key, key.split(".", 1)[0]})
    return frozenset(keys)


def load_case(path) -> Case:
    """Read and validate a TOML case file."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8-sig")  # a byte-order mark is not part of the TOML
    except OSError as e:
        raise CaseFileError([f"{path}: cannot read case file ({e.strerror or e})"]) from None
    except UnicodeDecodeError as e:
        raise CaseFileError([f"{path}: not UTF-8 text (byte {e.start}); accepted: a TOML file saved as UTF-8"]) from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise CaseFileError([f"{path}: not valid TOML ({e})"]) from None
    return case_from_dict(data, source=str(path))


# -------------------------------------------------------------- writing ---
def _plain(v):
    """A dataclass value as TOML: tuples as lists, numbers as they are."""
    return [_plain(x) for x in v] if isinstance(v, (tuple, list)) else v


def _fields_dict(obj, name: str, skip=()) -> dict:
    """Every field of `obj` in `name`'s schema that is not None (floats written as floats)."""
    hints = typing.get_type_hints(type(obj))
    out = {}
    for k in _schema(name):
        v = getattr(obj, k)
        if k in skip or v is None:
            continue
        if float in (hints[k], *typing.get_args(hints[k])) and isinstance(v, int) and not isinstance(v, bool):
            v = float(v)
        out[k] = _plain(v)
    return out


def _box_dict(b: Box) -> dict:
    return {k: getattr(b, k) for k in _keys("box") if math.isfinite(getattr(b, k))}


def case_to_dict(case: Case) -> dict:
    """The case as a TOML-ready table (defaults written out, None omitted)."""
    s = case.shape
    kind = next(k for k, cls in SHAPES.items() if isinstance(s, cls))
    shape = {"kind": kind, **_fields_dict(s, kind)}
    leaders = []
    for r in case.leaders:
        d = {**_fields_dict(r, "leaders", skip=("region", "program")), "region": _box_dict(r.region)}
        if r.constrain == "xy":  # the default grip is not written
            del d["constrain"]
        p = r.program
        d.update(_fields_dict(p, "program", skip=("velocity", "ramp_steps") if p.table is not None else ("table",)))
        leaders.append(d)
    out = _fields_dict(case, "", skip=tuple(_TABLES))
    out.update(
        shape=shape,
        lattice={k: v for k, v in _fields_dict(case.lattice, "lattice").items() if k != "rotation" or v},
        neighbours=_fields_dict(case.neighbours, "neighbours"),
        rule=_fields_dict(case.rule, "rule"),
        leaders=leaders,
    )
    if case.fracture is not None:
        out["fracture"] = _fields_dict(case.fracture, "fracture")
    if case.tracked:
        out["tracked"] = [_fields_dict(t, "tracked") for t in case.tracked]
    out["gauge"] = _box_dict(case.gauge)
    out["frame"] = _fields_dict(case.frame, "frame")
    out["fem"] = _fields_dict(case.fem, "fem")
    out["relaxation"] = _fields_dict(case.relaxation, "relaxation")
    return out


def dumps(case: Case) -> str:
    """The case as TOML text."""
    return tomli_w.dumps(case_to_dict(case))


def is_case_file(spec: str) -> bool:
    """Whether `spec` names a case file (a .toml name or an existing
    file) rather than a catalogue case."""
    return spec.endswith(".toml") or Path(spec).is_file()


def resolve_case(spec: str) -> Case:
    """A catalogue name or the path of a .toml case file (its schema
    checked; the site checks are the caller's, `pbd.model.site_errors`)."""
    return load_case(Path(spec)) if is_case_file(spec) else get_case(spec)
