"""Case files: a `Case` as TOML and back, validated at load.

The schema (every key optional unless marked required)::

    name = "my_case"                 # required
    description = "..."
    steps = 150                      # PBD steps, >= 0
    saved_steps = [1, 40, 150]       # each in 0..steps
    figure_field = "pe1"             # pe1 | pe2
    relax_tol = 1e-6                 # stop once max PE2 < tol after loading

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
    anchored = true       # false: the paper's literal vote (not elastic)
    # nu = 0.3            # elastic only: -1 < nu <= 0.5 (stress), < 0.5 (strain)
    # plane = "stress"    # elastic only: stress | strain
    # damping = 0.6       # elastic only: relaxation factor in (0, 2)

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

Every error in a file is collected and reported at once, each on one line
naming the file, the key, the value and what is accepted.
"""

from __future__ import annotations

import difflib
import math
import tomllib
from pathlib import Path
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
    PLANES,
    RULES,
    Case,
    FEMSettings,
    Fracture,
    Frame,
    LeaderRegion,
    Lattice,
    Neighbours,
    Program,
    Rule,
    Tracked,
)
from .geometry import ASTM_D638, ASTMD638, Box, Polygon, Rectangle


class CaseFileError(ValueError):
    """Every problem found in a case file, one line each."""

    def __init__(self, errors: list[str]):
        self.errors = list(errors)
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


_BOX_KEYS = ("xmin", "xmax", "ymin", "ymax")


def _read_box(c: _Checker, data, key: str):
    t = c.table(data, key, _BOX_KEYS)
    vals = {k: c.get(t, key, k, _number, "a number (inf allowed)") for k in _BOX_KEYS if k in t}
    vals = {k: v for k, v in vals.items() if v is not _MISSING}
    try:
        return Box(**vals)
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
_TOP = (
    "name",
    "description",
    "steps",
    "saved_steps",
    "figure_field",
    "relax_tol",
    "shape",
    "lattice",
    "neighbours",
    "rule",
    "leaders",
    "fracture",
    "tracked",
    "gauge",
    "fem",
    "frame",
)


def case_from_dict(data: dict, source: str = "<case>") -> Case:
    """Validate a case table (as read from TOML) and build the `Case`.

    Raises `CaseFileError` listing every problem found.
    """
    c = _Checker(source)
    top = c.table(data, "", _TOP, required=("name", "shape", "leaders"))
    kw: dict[str, Any] = {}

    kw["name"] = c.get(top, "", "name", _string, "a string")
    kw["description"] = c.get(top, "", "description", _string, "a string", "")
    steps = c.get(top, "", "steps", _int_min(0), "an integer >= 0", 100)
    kw["steps"] = steps
    saved = c.get(top, "", "saved_steps", _steps_list, "a list of integers >= 0", ())
    if isinstance(steps, int) and any(s > steps for s in saved):
        c.error("saved_steps", list(saved), f"steps within 0..{steps} (the run's steps)")
        saved = ()
    kw["saved_steps"] = saved
    kw["figure_field"] = c.get(top, "", "figure_field", _choice(FIGURE_FIELDS), " | ".join(FIGURE_FIELDS), "pe1")
    kw["relax_tol"] = c.get(top, "", "relax_tol", _positive, "a number > 0", None)

    # shape
    shape = None
    if "shape" in top:
        st = top["shape"]
        kind = st.get("kind", _MISSING) if isinstance(st, dict) else _MISSING
        if kind == "rectangle":
            t = c.table(st, "shape", ("kind", "width", "height"), required=("width", "height"))
            w = c.get(t, "shape", "width", _positive, "a number > 0")
            h = c.get(t, "shape", "height", _positive, "a number > 0")
            if _MISSING not in (w, h):
                shape = Rectangle(w, h)
        elif kind == "astm":
            t = c.table(st, "shape", ("kind", "type", "scale"), required=("scale",))
            ty = c.get(t, "shape", "type", _choice(tuple(ASTM_D638)), " | ".join(ASTM_D638), "I")
            sc = c.get(t, "shape", "scale", _positive, "a number > 0 (lattice units per mm)")
            if _MISSING not in (ty, sc):
                shape = ASTMD638(ty, sc)
        elif kind == "polygon":
            t = c.table(st, "shape", ("kind", "vertices"), required=("vertices",))
            v = c.get(t, "shape", "vertices", _vertices, "a list of at least 3 [x, y] pairs")
            if v is not _MISSING:
                shape = _make(c, "shape.vertices", v, Polygon, vertices=v)
        else:
            c.error("shape.kind", kind, "rectangle | astm | polygon")
    kw["shape"] = shape

    # lattice
    lt = c.table(top.get("lattice", {}), "lattice", ("kind", "a", "b", "angle", "rotation"))
    lkw = dict(
        kind=c.get(lt, "lattice", "kind", _choice(LATTICES), " | ".join(LATTICES), "square"),
        a=c.get(lt, "lattice", "a", _positive, "a spacing > 0", 1.0),
        b=c.get(lt, "lattice", "b", _positive, "a spacing > 0", None),
        angle=c.get(lt, "lattice", "angle", _open_interval(0, 180), "an angle in (0, 180) degrees", None),
        rotation=c.get(lt, "lattice", "rotation", _finite, "an angle in degrees (anticlockwise)", 0.0),
    )
    kw["lattice"] = _make(c, "lattice", lt, Lattice, **lkw) if _MISSING not in lkw.values() else None

    nt = c.table(top.get("neighbours", {}), "neighbours", ("k", "second_shell", "tie"))
    kw["neighbours"] = Neighbours(
        k=c.get(nt, "neighbours", "k", _int_min(1), "an integer >= 1", None),
        second_shell=c.get(nt, "neighbours", "second_shell", _boolean, "true | false", False),
        tie=c.get(nt, "neighbours", "tie", _choice(TIES), " | ".join(TIES), "+x"),
    )
    frt = c.table(top.get("frame", {}), "frame", ("rule",))
    kw["frame"] = Frame(c.get(frt, "frame", "rule", _choice(FRAME_RULES), " | ".join(FRAME_RULES), "copy"))

    rt = c.table(top.get("rule", {}), "rule", ("name", "K", "anchored", "nu", "plane", "damping"))
    rkw = dict(
        name=c.get(rt, "rule", "name", _choice(RULES), " | ".join(RULES), "barycentre"),
        K=c.get(rt, "rule", "K", _finite, "a finite number", 0.0),
        anchored=c.get(rt, "rule", "anchored", _boolean, "true | false", True),
        nu=c.get(rt, "rule", "nu", _finite, "a finite number", None),
        plane=c.get(rt, "rule", "plane", _choice(PLANES), " | ".join(PLANES), None),
        damping=c.get(rt, "rule", "damping", _finite, "a finite number", None),
    )
    kw["rule"] = _make(c, "rule", rt, Rule, **rkw) if _MISSING not in rkw.values() else None

    # leaders
    leaders = []
    lead = top.get("leaders", [])
    if not isinstance(lead, list) or not lead:
        if "leaders" in top:
            c.error("leaders", lead, "an array of [[leaders]] tables (at least one)")
    else:
        for i, ld in enumerate(lead):
            key = f"leaders[{i}]"
            t = c.table(ld, key, ("name", "region", "velocity", "ramp_steps", "table", "release_step", "constrain"), required=("region",))
            if not t:
                continue
            region = _read_box(c, t.get("region", {}), f"{key}.region") if "region" in t else None
            vel = c.get(t, key, "velocity", _pair, "[vx, vy] (units per step)", (0.0, 0.0))
            ramp = c.get(t, key, "ramp_steps", _int_min(0), "an integer >= 0", 0)
            table = c.get(t, key, "table", _rows3, "rows of [step, ux, uy] with steps >= 0 increasing", None)
            if table is not None and ("velocity" in t or "ramp_steps" in t):
                c.errors.append(f"{source}: {key}: give either velocity/ramp_steps or table, not both")
            rel = c.get(t, key, "release_step", _int_min(1), "an integer >= 1", None)
            if isinstance(rel, int) and isinstance(steps, int) and rel > steps:
                c.error(f"{key}.release_step", rel, f"a step within 1..{steps}")
            name = c.get(t, key, "name", _string, "a string", f"leaders {i}")
            con = c.get(t, key, "constrain", _constraint, " | ".join(map(repr, CONSTRAINTS)), "xy")
            if region is not None and _MISSING not in (vel, ramp, table, rel, name, con):
                prog = _make(c, key, t, Program, velocity=vel, ramp_steps=ramp, table=table)
                if prog is not None:
                    leaders.append(LeaderRegion(name, region, prog, rel, con))
    kw["leaders"] = tuple(leaders)

    kw["fracture"] = None
    if "fracture" in top:
        ft = c.table(
            top["fracture"], "fracture",
            ("first_shell", "second_shell", "s", "fictitious", "distance", "leader_bonds"), required=("first_shell",),
        )
        fkw = dict(
            first_shell=c.get(ft, "fracture", "first_shell", _positive, "a threshold > 0"),
            second_shell=c.get(ft, "fracture", "second_shell", _positive, "a threshold > 0", None),
            s=c.get(ft, "fracture", "s", _nonneg, "a number >= 0", 1.0),
            fictitious=c.get(ft, "fracture", "fictitious", _choice(FICTITIOUS), " | ".join(FICTITIOUS), "neutral"),
            distance=c.get(ft, "fracture", "distance", _choice(DISTANCES), " | ".join(DISTANCES), "euclidean"),
            leader_bonds=c.get(ft, "fracture", "leader_bonds", _boolean, "true | false", True),
        )
        if fkw["second_shell"] is not None and not kw["neighbours"].second_shell:
            c.error("fracture.second_shell", fkw["second_shell"], "no value unless neighbours.second_shell = true")
        elif _MISSING not in fkw.values():
            kw["fracture"] = Fracture(**fkw)

    tracked = []
    tr = top.get("tracked", [])
    if not isinstance(tr, list):
        c.error("tracked", tr, "an array of [[tracked]] tables")
        tr = []
    for i, tt in enumerate(tr):
        key = f"tracked[{i}]"
        t = c.table(tt, key, ("label", "x", "y"), required=("x", "y"))
        x = c.get(t, key, "x", _finite, "a number")
        y = c.get(t, key, "y", _finite, "a number")
        label = c.get(t, key, "label", _string, "a string", f"site {i + 1}")
        if _MISSING not in (x, y, label):
            tracked.append(Tracked(label, x, y))
    kw["tracked"] = tuple(tracked)

    kw["gauge"] = _read_box(c, top["gauge"], "gauge") if "gauge" in top else None

    et = c.table(top.get("fem", {}), "fem", ("model", "nu", "plane", "order", "h"))
    ekw = dict(
        model=c.get(et, "fem", "model", _choice(FEM_MODELS), " | ".join(FEM_MODELS), "linear"),
        nu=c.get(et, "fem", "nu", _open_interval(-1, 1), "a Poisson ratio in (-1, 1)", 0.3),
        plane=c.get(et, "fem", "plane", _choice(PLANES), " | ".join(PLANES), "stress"),
        order=c.get(et, "fem", "order", lambda v: v if v in (1, 2) and not isinstance(v, bool) else _MISSING, "1 | 2", 2),
        h=c.get(et, "fem", "h", _positive, "a mesh size > 0", 1.0),
    )
    kw["fem"] = None
    if _MISSING not in ekw.values():
        try:
            kw["fem"] = FEMSettings(**ekw)
        except ValueError as e:  # a combination of keys (nu with plane strain)
            c.errors.append(f"{source}: {e}")

    if c.errors:
        raise CaseFileError(c.errors)
    if any(v is None for k, v in kw.items() if k in ("shape", "lattice", "rule", "fem")) or kw["name"] is _MISSING:
        raise CaseFileError(c.errors or [f"{source}: incomplete case"])
    try:
        return Case(**kw)
    except ValueError as e:
        raise CaseFileError([f"{source}: {e}"]) from None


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
def _box_dict(b: Box) -> dict:
    return {k: getattr(b, k) for k in _BOX_KEYS if math.isfinite(getattr(b, k))}


def case_to_dict(case: Case) -> dict:
    """The case as a TOML-ready table (defaults written out, None omitted)."""
    s = case.shape
    if isinstance(s, Rectangle):
        shape = {"kind": "rectangle", "width": float(s.width), "height": float(s.height)}
    elif isinstance(s, ASTMD638):
        shape = {"kind": "astm", "type": s.type, "scale": float(s.scale)}
    else:
        shape = {"kind": "polygon", "vertices": [list(v) for v in s.vertices]}
    lat = {"kind": case.lattice.kind, "a": float(case.lattice.a)}
    if case.lattice.b is not None:
        lat["b"] = float(case.lattice.b)
    if case.lattice.angle is not None:
        lat["angle"] = float(case.lattice.angle)
    if case.lattice.rotation:
        lat["rotation"] = float(case.lattice.rotation)
    neigh = {"second_shell": case.neighbours.second_shell, "tie": case.neighbours.tie}
    if case.neighbours.k is not None:
        neigh["k"] = case.neighbours.k
    leaders = []
    for r in case.leaders:
        d = {"name": r.name, "region": _box_dict(r.region)}
        if r.program.table is not None:
            d["table"] = [list(row) for row in r.program.table]
        else:
            d["velocity"] = list(r.program.velocity)
            d["ramp_steps"] = r.program.ramp_steps
        if r.release_step is not None:
            d["release_step"] = r.release_step
        if r.constrain != "xy":
            d["constrain"] = r.constrain
        leaders.append(d)
    out = {
        "name": case.name,
        "description": case.description,
        "steps": case.steps,
        "saved_steps": list(case.saved_steps),
        "figure_field": case.figure_field,
    }
    if case.relax_tol is not None:
        out["relax_tol"] = case.relax_tol
    out.update(
        shape=shape,
        lattice=lat,
        neighbours=neigh,
        rule=_rule_dict(case.rule),
        leaders=leaders,
    )
    if case.fracture is not None:
        fr = case.fracture
        f = {"first_shell": float(fr.first_shell), "s": float(fr.s), "fictitious": fr.fictitious,
             "distance": fr.distance, "leader_bonds": fr.leader_bonds}
        if case.fracture.second_shell is not None:
            f["second_shell"] = float(case.fracture.second_shell)
        out["fracture"] = f
    if case.tracked:
        out["tracked"] = [{"label": t.label, "x": float(t.x), "y": float(t.y)} for t in case.tracked]
    out["gauge"] = _box_dict(case.gauge)
    out["frame"] = {"rule": case.frame.rule}
    fem = case.fem
    out["fem"] = {"model": fem.model, "nu": float(fem.nu), "plane": fem.plane, "order": fem.order, "h": float(fem.h)}
    return out


def _rule_dict(rule: Rule) -> dict:
    d = {"name": rule.name, "K": float(rule.K), "anchored": rule.anchored}
    for key in ("nu", "plane", "damping"):
        v = getattr(rule, key)
        if v is not None:
            d[key] = v
    return d


def dumps(case: Case) -> str:
    """The case as TOML text."""
    return tomli_w.dumps(case_to_dict(case))


def check_sites(case: Case, source: str, max_memory: int | None = None) -> None:
    """Refuse a case whose lattice does not fit its shape or leader regions.

    These checks need the lattice sites, so they run after the schema
    checks: a shape with no site, a leader region that selects no site, a
    neighbourhood larger than the lattice offers.
    """
    from .pbd import build_model
    from .pbd.memory import check_run_memory

    try:
        check_run_memory(case, max_bytes=max_memory, n_saved=0)  # the model alone, before it is built
    except ValueError as e:
        raise CaseFileError([f"{source}: {e}"]) from None
    try:
        build_model(case)
    except ValueError as e:
        msg = str(e)
        key = "lattice"
        if msg.startswith("shape"):
            key = "shape"
        elif "neighbours.k" in msg:
            key = "neighbours.k"
        else:
            for i, r in enumerate(case.leaders):
                if f"leader region {r.name!r}" in msg:
                    key = f"leaders[{i}].region"
                    break
        raise CaseFileError([f"{source}: {key}: {msg}"]) from None


def resolve_case(spec: str, max_memory: int | None = None) -> Case:
    """A catalogue name or the path of a .toml case file (fully checked;
    `max_memory` bounds the model built to check it, see `pbd.memory`)."""
    from .catalogue import get_case

    p = Path(spec)
    if spec.endswith(".toml") or p.is_file():
        case = load_case(p)
        check_sites(case, str(p), max_memory)
        return case
    return get_case(spec)
