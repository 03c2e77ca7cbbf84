"""Case files: round trip, validation (one keyed line per error, all at once)."""

import tomllib

import pytest

from pbd_vs_fem.casefile import CaseFileError, case_from_dict, dumps, load_case
from pbd_vs_fem.catalogue import CASES

BASE = {
    "name": "strip",
    "steps": 20,
    "saved_steps": [0, 10, 20],
    "shape": {"kind": "rectangle", "width": 10.0, "height": 4.0},
    "lattice": {"kind": "square", "a": 1.0},
    "leaders": [
        {"name": "left", "region": {"xmax": 0.5}},
        {"name": "right", "region": {"xmin": 9.5}, "velocity": [0.1, 0.0], "ramp_steps": 10},
    ],
}


def _errors(data):
    with pytest.raises(CaseFileError) as e:
        case_from_dict(data, "case.toml")
    return e.value.errors


def _with(path, value):
    import copy

    d = copy.deepcopy(BASE)
    *head, last = path
    t = d
    for k in head:
        t = t.setdefault(k, {}) if isinstance(k, str) else t[k]
    t[last] = value
    return d


@pytest.mark.parametrize("name", list(CASES))
def test_catalogue_round_trips_through_toml(name):
    case = CASES[name]
    assert case_from_dict(tomllib.loads(dumps(case)), name) == case


def test_a_valid_file_loads(tmp_path):
    p = tmp_path / "c.toml"
    p.write_text(dumps(case_from_dict(BASE)))
    case = load_case(p)
    assert case.name == "strip" and case.k == 4 and len(case.leaders) == 2
    assert case.leader_displacements(15).tolist() == [[0, 0], [1.0, 0]]


@pytest.mark.parametrize(
    "path, value, key",
    [
        (("stepz",), 3, "stepz: unknown key; did you mean 'steps'?"),
        (("steps",), -1, "steps = -1"),
        (("saved_steps",), [0, 30], "saved_steps = [0, 30]"),
        (("lattice", "a"), 0.0, "lattice.a = 0.0"),
        (("lattice", "a"), -1, "lattice.a = -1"),
        (("lattice", "kind"), "squar", "lattice.kind = 'squar'"),
        (("lattice", "angle"), 190.0, "lattice.angle = 190.0"),
        (("neighbours", "k"), 0, "neighbours.k = 0"),
        (("rule", "name"), "median", "rule.name = 'median'"),
        (("rule", "K"), 0.5, "rule.K = 0.5 is used only by rule 'poisson'"),
        (("fem", "nu"), 1.0, "fem.nu = 1.0"),
        (("fem", "nu"), -1.0, "fem.nu = -1.0"),
        (("fem", "order"), 3, "fem.order = 3"),
        (("fem", "modle"), "linear", "fem.modle: unknown key; did you mean 'model'?"),
        (("fracture",), {"first_shell": 0.0}, "fracture.first_shell = 0.0"),
        (("fracture",), {"first_shell": 2.0, "second_shell": 2.0}, "fracture.second_shell = 2.0"),
        (("shape",), {"kind": "polygon", "vertices": [[0, 0], [1, 1], [1, 0], [0, 1]]}, "shape.vertices: Polygon is not simple"),
        (("shape",), {"kind": "circle"}, "shape.kind = 'circle'"),
        (("shape", "width"), "wide", "shape.width = 'wide'"),
        (("leaders", 1, "velocity"), [1.0], "leaders[1].velocity = [1.0]"),
        (("leaders", 0, "region"), {"xmin": 3, "xmax": 1}, "leaders[0].region"),
        (("leaders", 0, "release_step"), 50, "leaders[0].release_step = 50"),
        (("leaders", 0, "table"), [[5, 0, 0], [2, 1, 0]], "leaders[0].table"),
        (("leaders",), [], "leaders = []"),
        (("relax_tol",), 0, "relax_tol = 0"),
    ],
)
def test_each_error_names_the_file_key_and_value(path, value, key):
    errors = _errors(_with(path, value))
    assert any(e.startswith("case.toml: ") and key in e for e in errors), errors


def test_all_errors_are_reported_at_once():
    d = _with(("steps",), -3)
    d["lattice"]["kind"] = "squar"
    d["fem"] = {"nu": 2.0, "h": 0}
    errors = _errors(d)
    assert len(errors) == 4, errors
    assert all("\n" not in e for e in errors)


def test_missing_required_keys():
    errors = _errors({"steps": 3})
    assert any("name = (missing)" in e for e in errors)
    assert any("shape = (missing)" in e for e in errors)
    assert any("leaders = (missing)" in e for e in errors)


def test_unreadable_and_malformed_files(tmp_path):
    with pytest.raises(CaseFileError, match="cannot read case file"):
        load_case(tmp_path / "missing.toml")
    p = tmp_path / "bad.toml"
    p.write_text("name = \n")
    with pytest.raises(CaseFileError, match="not valid TOML"):
        load_case(p)


def test_the_schema_names_only_dataclass_fields():
    from pbd_vs_fem import casefile_keys

    assert casefile_keys.unknown_checks() == []
    # the keys of each table are its dataclass's fields
    from dataclasses import fields

    from pbd_vs_fem.case import FEMSettings, Fracture, Lattice, Rule

    for name, cls in [("lattice", Lattice), ("rule", Rule), ("fracture", Fracture), ("fem", FEMSettings)]:
        assert casefile_keys.keys(name) == tuple(f.name for f in fields(cls))


def test_a_field_added_to_a_dataclass_is_a_case_file_key(monkeypatch):
    """A new field is read (with its type's check), validated by the
    dataclass, written back, and listed among the accepted keys."""
    from dataclasses import dataclass

    from pbd_vs_fem import casefile
    from pbd_vs_fem.case import Lattice

    @dataclass(frozen=True)
    class JitteredLattice(Lattice):
        jitter: float = 0.0

        def __post_init__(self):
            super().__post_init__()
            if not 0 <= self.jitter < 0.5:
                raise ValueError(f"lattice.jitter must be in [0, 0.5), got {self.jitter!r}")

    monkeypatch.setitem(casefile.SECTIONS, "lattice", JitteredLattice)
    case = case_from_dict(_with(("lattice", "jitter"), 0.25))
    assert case.lattice.jitter == 0.25 and case.lattice.kind == "square"
    assert case_from_dict(tomllib.loads(dumps(case))) == case
    assert case_from_dict(BASE).lattice.jitter == 0.0
    assert _errors(_with(("lattice", "jitter"), "x")) == ["case.toml: lattice.jitter = 'x': expected a finite number"]
    assert _errors(_with(("lattice", "jitter"), 0.7)) == ["case.toml: lattice: lattice.jitter must be in [0, 0.5), got 0.7"]
    (err,) = _errors(_with(("lattice", "jiter"), 0.1))
    assert "did you mean 'jitter'?" in err and err.endswith("accepted: kind, a, b, angle, rotation, jitter")


def _site_case(**changes):
    import copy

    d = copy.deepcopy(BASE)
    d.update(changes)
    return case_from_dict(d, "case.toml")


@pytest.mark.parametrize(
    "changes, keys",
    [
        ({"neighbours": {"k": 500}}, ["neighbours.k"]),
        ({"shape": {"kind": "polygon", "vertices": [[0.2, 0.2], [0.8, 0.2], [0.5, 0.8]]},
          "leaders": [{"region": {"xmin": 0.5, "xmax": 0.6}}]}, ["shape"]),
        ({"leaders": [{"name": "left", "region": {"xmax": 0.5}}, {"name": "far", "region": {"xmin": 50.0}},
                      {"name": "twice", "region": {"xmax": 0.5}}]}, ["leaders[1].region", "leaders[2].region"]),
        ({"tracked": [{"x": 5.0, "y": 2.0}, {"label": "off", "x": 40.0, "y": 2.0}]}, ["tracked[1]"]),
        ({}, []),
    ],
)
def test_site_errors_are_keyed_and_are_build_models_own(changes, keys):
    """The geometry checks come keyed from `site_errors`, each message the
    one `build_model` raises for it; the case reader reports them under those keys."""
    from pbd_vs_fem.cli.common import check_sites
    from pbd_vs_fem.pbd import build_model
    from pbd_vs_fem.pbd.model import site_errors

    case = _site_case(**changes)
    errors = site_errors(case)
    assert list(errors) == keys
    if not keys:
        check_sites(case, "case.toml")
        build_model(case)
        return
    with pytest.raises(ValueError) as e:
        build_model(case)
    assert str(e.value) == errors[keys[0]]
    with pytest.raises(CaseFileError) as e:
        check_sites(case, "case.toml")
    assert e.value.errors == [f"case.toml: {k}: {m}" for k, m in errors.items()]


def test_the_poisson_rules_da_form_is_read_checked_and_written_only_where_not_the_default():
    """rule.da: "sign" reads and round-trips; the default "linear" is left
    out of the file (a case written before the key existed reads the
    same); an unknown form and a form on a rule without the lateral
    coupling are one keyed line each, naming what is accepted."""
    poisson = _with(("rule",), {"name": "poisson", "K": 0.01, "da": "sign"})
    case = case_from_dict(poisson)
    assert case.rule.da == "sign"
    assert 'da = "sign"' in dumps(case) and case_from_dict(tomllib.loads(dumps(case))) == case
    default = case_from_dict(_with(("rule",), {"name": "poisson", "K": 0.01}))
    assert default.rule.da == "linear" and "da =" not in dumps(default)
    assert _errors(_with(("rule",), {"name": "poisson", "K": 0.01, "da": "cubic"})) == [
        "case.toml: rule: unknown rule.da 'cubic'; accepted: linear, sign"]
    assert _errors(_with(("rule",), {"name": "poisson", "K": 0.01, "da": 1})) == [
        "case.toml: rule.da = 1: expected a string"]
    assert _errors(_with(("rule", "da"), "sign")) == [
        "case.toml: rule: rule.da = 'sign' is used only by rule 'poisson'; got rule 'barycentre'"]
