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
    da = "linear"         # poisson only, da's form: linear -(y0 - y_c)/h | sign -sign(y0 - y_c)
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
it builds, so a field added there is a key here; `pbd_vs_fem.casefile_keys`
says which keys each table holds and what each accepts, this module reads
a file with it into a `Case` and writes a `Case` back.
Every error in a file is collected and reported at once, each on one line
naming the file, the key, the value and what is accepted; the checks that
need the lattice sites (`pbd.model.site_errors`, which the command line
runs on the case read here) are made even when the schema checks fail, on
a stand-in case (`CaseFileError.stand_in`).
"""

from __future__ import annotations

import difflib
import math
import tomllib
import typing
from pathlib import Path
from typing import Any, Callable

import tomli_w

from .case import Case, Fracture, LeaderRegion, Program, Tracked
from .casefile_keys import MISSING, SECTIONS, SHAPES, TABLES, key_checks, keys, required_keys
from .catalogue import get_case
from .geometry import Box

#: The sections read from a table of their own, each at its defaults where
#: the file leaves it out.
DEFAULTED = ("lattice", "neighbours", "frame", "rule", "fem", "relaxation")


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


# -------------------------------------------------------------- checker ---
class _Checker:
    """Collects errors while reading a nested TOML table."""

    def __init__(self, source: str):
        self.source = source
        self.errors: list[str] = []

    def error(self, key: str, value: Any, accepted: str) -> None:
        shown = "(missing)" if value is MISSING else repr(value)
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
                self.error(_join(key, k), MISSING, "a value (required key)")
        return data

    def get(self, data: dict, key: str, name: str, check: Callable[[Any], Any], accepted: str, default=MISSING):
        if name not in data:
            return default
        v = data[name]
        try:
            out = check(v)
        except (TypeError, ValueError):
            out = MISSING
        if out is MISSING:
            self.error(_join(key, name), v, accepted)
            return default
        return out


def _join(key: str, name) -> str:
    if isinstance(name, int):
        return f"{key}[{name}]"
    return f"{key}.{name}" if key else str(name)


def _read_fields(c: _Checker, t: dict, key: str, name: str, skip=()) -> dict | None:
    """The checked values of the keys present in table `t` (None if one is bad)."""
    out, bad = {}, False
    for k, kc in key_checks(name).items():
        if k in skip or k not in t:
            continue
        v = c.get(t, key, k, kc.check, kc.accepted)
        if v is MISSING:
            bad = True
        else:
            out[k] = v
    return None if bad else out


def _read_table(c: _Checker, data, key: str, name: str):
    """Read table `data` at `key` as section `name`; the dataclass, or None."""
    t = c.table(data, key, keys(name), required=required_keys(name))
    kw = _read_fields(c, t, key, name)
    return None if kw is None else _make(c, key, SECTIONS[name], **kw)


def _read_box(c: _Checker, data, key: str):
    t = c.table(data, key, keys("box"))
    kw = _read_fields(c, t, key, "box") or {}
    try:
        return Box(**kw)
    except ValueError as e:
        c.error(key, data, f"a non-empty box ({e})")
        return None


def _make(c: _Checker, key: str, factory, **kw):
    """Build a dataclass, turning its own ValueError into a keyed error."""
    try:
        return factory(**kw)
    except ValueError as e:
        c.errors.append(f"{c.source}: {key}: {e}")
        return None


# -------------------------------------------------------------- reading ---
def _read_scalars(c: _Checker, top: dict) -> dict:
    """The top level's own keys (name, steps, ...), saved_steps within the run."""
    kw: dict[str, Any] = {"description": "", **(_read_fields(c, top, "", "", skip=tuple(TABLES)) or {})}
    steps = _steps(kw)
    if "saved_steps" in kw and isinstance(steps, int) and any(s > steps for s in kw["saved_steps"]):
        c.error("saved_steps", list(kw["saved_steps"]), f"steps within 0..{steps} (the run's steps)")
        del kw["saved_steps"]
    return kw


def _steps(kw: dict):
    """The run's steps as read (the Case's default where the file gives none)."""
    return kw.get("steps", Case.__dataclass_fields__["steps"].default)


def _read_shape(c: _Checker, top: dict):
    """The [shape] table as the shape class its kind names; None if in error or absent."""
    if "shape" not in top:
        return None
    st = top["shape"]
    kind = st.get("kind", MISSING) if isinstance(st, dict) else MISSING
    if kind not in SHAPES:
        c.error("shape.kind", kind, " | ".join(SHAPES))
        return None
    t = c.table(st, "shape", keys(kind), required=required_keys(kind))
    skw = _read_fields(c, t, "shape", kind)
    if skw is None or not all(k in skw for k in required_keys(kind)):
        return None
    return _make(c, "shape.vertices" if kind == "polygon" else "shape", SHAPES[kind], **skw)


def _read_leader(c: _Checker, ld, i: int, steps) -> LeaderRegion | None:
    """One [[leaders]] table: the LeaderRegion's keys and its Program's, in one table."""
    key = f"leaders[{i}]"
    t = c.table(ld, key, keys("leaders"), required=required_keys("leaders"))
    if not t:
        return None
    region = _read_box(c, t["region"], f"{key}.region") if "region" in t else None
    pkw = _read_fields(c, t, key, "program")
    if pkw is not None and "table" in pkw and ("velocity" in t or "ramp_steps" in t):
        c.errors.append(f"{c.source}: {key}: give either velocity/ramp_steps or table, not both")
        pkw = None
    lkw = _read_fields(c, t, key, "leaders", skip=("region", "program"))
    rel = (lkw or {}).get("release_step")
    if rel is not None and isinstance(steps, int) and rel > steps:
        c.error(f"{key}.release_step", rel, f"a step within 1..{steps}")
        lkw = None
    if region is None or pkw is None or lkw is None:
        return None
    prog = _make(c, key, Program, **pkw)
    if prog is None:
        return None
    lkw.setdefault("name", f"leaders {i}")
    return _make(c, key, LeaderRegion, region=region, program=prog, **lkw)


def _read_leaders(c: _Checker, top: dict, steps) -> tuple[LeaderRegion, ...]:
    """The leader regions read without error (at least one table required)."""
    lead = top.get("leaders", [])
    if not isinstance(lead, list) or not lead:
        if "leaders" in top:
            c.error("leaders", lead, "an array of [[leaders]] tables (at least one)")
        return ()
    read = (_read_leader(c, ld, i, steps) for i, ld in enumerate(lead))
    return tuple(r for r in read if r is not None)


def _read_fracture(c: _Checker, top: dict, neighbours) -> Fracture | None:
    """The [fracture] table; a second-shell threshold needs a second shell."""
    if "fracture" not in top:
        return None
    ft = c.table(top["fracture"], "fracture", keys("fracture"), required=required_keys("fracture"))
    fkw = _read_fields(c, ft, "fracture", "fracture")
    if fkw is None:
        return None
    if fkw.get("second_shell") is not None and not (neighbours and neighbours.second_shell):
        c.error("fracture.second_shell", fkw["second_shell"], "no value unless neighbours.second_shell = true")
        return None
    if not all(k in fkw for k in required_keys("fracture")):
        return None
    return _make(c, "fracture", Fracture, **fkw)


def _read_tracked(c: _Checker, top: dict) -> tuple[Tracked, ...]:
    """The tracked sites read without error."""
    tracked = []
    for i, tt in enumerate(_tracked_tables(top)):
        key = f"tracked[{i}]"
        t = c.table(tt, key, keys("tracked"), required=required_keys("tracked"))
        tkw = _read_fields(c, t, key, "tracked")
        if tkw is None or not all(k in tkw for k in required_keys("tracked")):
            continue
        tkw.setdefault("label", f"site {i + 1}")
        one = _make(c, key, Tracked, **tkw)
        if one is not None:
            tracked.append(one)
    return tuple(tracked)


def _tracked_tables(top: dict) -> list:
    tr = top.get("tracked", [])
    return tr if isinstance(tr, list) else []


def _read_case_tables(c: _Checker, top: dict) -> dict:
    """Every Case field the file gives, in the order its errors are reported
    (None or fewer items for a table in error)."""
    kw = _read_scalars(c, top)
    kw["shape"] = _read_shape(c, top)
    for name in DEFAULTED:
        kw[name] = _read_table(c, top.get(name, {}), name, name)
    kw["leaders"] = _read_leaders(c, top, _steps(kw))
    kw["fracture"] = _read_fracture(c, top, kw["neighbours"])
    if not isinstance(top.get("tracked", []), list):
        c.error("tracked", top["tracked"], "an array of [[tracked]] tables")
    kw["tracked"] = _read_tracked(c, top)
    kw["gauge"] = _read_box(c, top["gauge"], "gauge") if "gauge" in top else None
    return kw


def case_from_dict(data: dict, source: str = "<case>") -> Case:
    """Validate a case table (as read from TOML) and build the `Case`.

    Raises `CaseFileError` listing every problem found.
    """
    c = _Checker(source)
    top = c.table(data, "", keys(""), required=required_keys(""))
    kw = _read_case_tables(c, top)
    if c.errors:
        raise CaseFileError(c.errors, _stand_in(kw, top), _error_keys(c.errors, source))
    if any(kw[k] is None for k in ("shape", *DEFAULTED)) or "name" not in kw:
        raise CaseFileError([f"{source}: incomplete case"])
    try:
        return Case(**kw)
    except ValueError as e:
        raise CaseFileError([f"{source}: {e}"]) from None


def _stand_in(kw: dict, top: dict) -> Case | None:
    """The case read, each table in error at its defaults, for the site
    checks: None unless the shape, every leader region and every tracked
    point were read."""
    lead = top.get("leaders", [])
    n_leaders = len(lead) if isinstance(lead, list) else -1
    if kw.get("shape") is None or len(kw["leaders"]) != n_leaders or len(kw["tracked"]) != len(_tracked_tables(top)):
        return None
    kw = {"name": "stand-in", **kw}
    for name in DEFAULTED:
        if kw[name] is None:
            kw[name] = SECTIONS[name]()
    try:
        return Case(**kw)
    except (TypeError, ValueError):
        return None


def _error_keys(errors: list[str], source: str) -> frozenset:
    """The case-file keys (``lattice.kind``, ``leaders[1]``) the errors name."""
    found = set()
    for line in errors:
        key = line[len(source) + 2:].split(" = ", 1)[0].split(": ", 1)[0]
        found.update({key, key.split(".", 1)[0]})
    return frozenset(found)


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
    """Every field of `obj` in `name`'s keys that is not None (floats written as floats)."""
    hints = typing.get_type_hints(type(obj))
    out = {}
    for k in key_checks(name):
        v = getattr(obj, k)
        if k in skip or v is None:
            continue
        if float in (hints[k], *typing.get_args(hints[k])) and isinstance(v, int) and not isinstance(v, bool):
            v = float(v)
        out[k] = _plain(v)
    return out


def _without_default(d: dict, obj, key: str) -> dict:
    """`d` less `key` where `obj` holds its dataclass default: a key left
    out at its default reads a case written out as it read before the key
    existed."""
    default = type(obj).__dataclass_fields__[key].default
    return {k: v for k, v in d.items() if k != key or v != default}


def _box_dict(b: Box) -> dict:
    return {k: getattr(b, k) for k in keys("box") if math.isfinite(getattr(b, k))}


def _leader_dict(r: LeaderRegion) -> dict:
    d = {**_fields_dict(r, "leaders", skip=("region", "program")), "region": _box_dict(r.region)}
    if r.constrain == "xy":  # the default grip is not written
        del d["constrain"]
    p = r.program
    d.update(_fields_dict(p, "program", skip=("velocity", "ramp_steps") if p.table is not None else ("table",)))
    return d


def case_to_dict(case: Case) -> dict:
    """The case as a TOML-ready table (defaults written out, None omitted)."""
    s = case.shape
    kind = next(k for k, cls in SHAPES.items() if isinstance(s, cls))
    out = _fields_dict(case, "", skip=tuple(TABLES))
    out.update(
        shape={"kind": kind, **_fields_dict(s, kind)},
        lattice={k: v for k, v in _fields_dict(case.lattice, "lattice").items() if k != "rotation" or v},
        neighbours=_fields_dict(case.neighbours, "neighbours"),
        rule=_without_default(_fields_dict(case.rule, "rule"), case.rule, "da"),
        leaders=[_leader_dict(r) for r in case.leaders],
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
