"""Property-based tests of case files: valid files run, mutated files are refused.

Valid cases are generated within a small size (a few hundred sites, a few
steps) so that each example runs in milliseconds.
"""

import copy

import numpy as np
import pytest
import tomli_w
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pbd_vs_fem.case import COORDINATION, LATTICES
from pbd_vs_fem.cli import main

_SETTINGS = settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])


@st.composite
def valid_cases(draw):
    kind = draw(st.sampled_from(LATTICES))
    a = draw(st.floats(0.8, 1.25))
    width = draw(st.floats(4.0, 9.0)) * a
    height = draw(st.floats(3.0, 7.0)) * a
    lattice = {"kind": kind, "a": a}
    if kind in ("rectangular", "centred_rectangular", "oblique"):
        lattice["b"] = draw(st.floats(1.1, 1.8)) * a
    if kind == "oblique":
        lattice["angle"] = draw(st.floats(60.0, 85.0))
    cn = COORDINATION[kind]
    neighbours = {"k": draw(st.sampled_from([cn, max(cn - 1, 2), 5])), "second_shell": draw(st.booleans())}
    rule = draw(st.sampled_from(["barycentre", "distance_weighted", "poisson"]))
    rule_t = {"name": rule, "anchored": draw(st.booleans())}
    if rule == "poisson":
        rule_t["K"] = draw(st.floats(0.0, 0.05))
    steps = draw(st.integers(0, 6))
    speed = draw(st.floats(0.0, 0.3))
    data = {
        "name": "generated",
        "steps": steps,
        "saved_steps": sorted(set(draw(st.lists(st.integers(0, steps), max_size=3)))),
        "shape": {"kind": "rectangle", "width": width, "height": height},
        "lattice": lattice,
        "neighbours": neighbours,
        "rule": rule_t,
        "leaders": [
            # the origin is a lattice site, so a band at x = 0 always holds one
            {"name": "left", "region": {"xmax": 0.25 * a}},
            {"name": "right", "region": {"xmin": width - 2.0 * a}, "velocity": [speed, 0.0], "ramp_steps": steps},
        ],
        "fem": {"nu": draw(st.floats(-0.9, 0.49)), "order": draw(st.sampled_from([1, 2]))},
    }
    if draw(st.booleans()):
        data["fracture"] = {"first_shell": draw(st.floats(1.5, 4.0)) * a, "s": draw(st.floats(0.5, 1.5))}
        if neighbours["second_shell"]:
            data["fracture"]["second_shell"] = draw(st.floats(2.0, 5.0)) * a
    return data


def _write(tmp_path, data, name="case.toml"):
    p = tmp_path / name
    p.write_text(tomli_w.dumps(data))
    return p


@_SETTINGS
@given(data=valid_cases())
def test_generated_valid_case_files_run(tmp_path_factory, data):
    tmp = tmp_path_factory.mktemp("valid")
    p = _write(tmp, data)
    out = tmp / "out"
    args = ["run", str(p), "--out", str(out), "--every", "1", "--no-figures"]
    with pytest.MonkeyPatch.context() as mp:
        refusals = []
        mp.setattr("sys.stderr", _Tee(refusals))
        code = main(args)
    if code == 2:
        # the one refusal a valid file may meet: a Poisson K past the case's
        # inversion bound (physics, not syntax); the run goes through when allowed
        text = "".join(refusals)
        assert data["rule"]["name"] == "poisson" and "turns a lattice triangle inside out" in text, text
        assert not out.exists()
        code = main(args + ["--allow-inversion"])
    assert code == 0
    with np.load(out / "pbd.npz") as z:
        S = data["steps"] + 1
        N = len(z["reference"])
        assert z["positions"].shape == (S, N, 2)
        assert z["pe1"].shape == z["pe2"].shape == (S, N)
        assert np.array_equal(z["positions"][0], z["reference"])
        assert np.isfinite(z["positions"]).all()


class _Tee:
    """A stderr stand-in that keeps what is written."""

    def __init__(self, into):
        self.into = into

    def write(self, text):
        self.into.append(text)
        return len(text)

    def flush(self):
        pass


def _set(d, path, value):
    t = d
    for k in path[:-1]:
        t = t[k]
    if value is _DELETE:
        del t[path[-1]]
    else:
        t[path[-1]] = value


_DELETE = object()

#: (path, value, the key the message must name)
MUTATIONS = [
    (("lattice", "a"), 0.0, "lattice.a"),
    (("lattice", "a"), -1.0, "lattice.a"),
    (("lattice", "kind"), "pentagonal", "lattice.kind"),
    (("lattice", "spacing"), 1.0, "lattice.spacing"),
    (("neighbours", "k"), 0, "neighbours.k"),
    (("neighbours", "k"), 500, "neighbours.k"),
    (("rule", "name"), "median", "rule.name"),
    (("fem", "nu"), 1.0, "fem.nu"),
    (("fem", "nu"), -1.5, "fem.nu"),
    (("fem", "order"), 0, "fem.order"),
    (("steps",), -1, "steps"),
    (("steps",), 2.5, "steps"),
    (("name",), _DELETE, "name"),
    (("shape", "width"), 0.0, "shape.width"),
    (("shape", "kind"), "ellipse", "shape.kind"),
    (("leaders", 0, "region"), {"xmin": 100.0}, "leaders[0].region"),
    (("leaders", 1, "region"), {"ymin": -50.0, "ymax": -40.0}, "leaders[1].region"),
    (("leaders", 1, "velocity"), [1.0, 2.0, 3.0], "leaders[1].velocity"),
    (("leaders", 1, "ramp_steps"), -3, "leaders[1].ramp_steps"),
    (("leaders", 0, "colour"), "red", "leaders[0].colour"),
    (("saved_steps",), [1000], "saved_steps"),
    (("fracture",), {"first_shell": -1.0}, "fracture.first_shell"),
]


@_SETTINGS
@given(data=valid_cases(), mutation=st.sampled_from(MUTATIONS))
def test_mutated_case_files_are_refused_naming_the_key(tmp_path_factory, capsys, data, mutation):
    path, value, key = mutation
    bad = copy.deepcopy(data)
    _set(bad, path, value)
    tmp = tmp_path_factory.mktemp("invalid")
    p = _write(tmp, bad)
    out = tmp / "out"
    capsys.readouterr()
    assert main(["run", str(p), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err and all(line.startswith(f"pbd-vs-fem: error: {p}: ") for line in err), err
    assert any(key in line for line in err), (key, err)
    assert not out.exists()


def test_polygon_and_astm_case_files_run(tmp_path):
    base = {
        "name": "poly",
        "steps": 3,
        "shape": {"kind": "polygon", "vertices": [[0, 0], [8, 0], [8, 3], [4, 6], [0, 3]]},
        "leaders": [{"region": {"xmax": 0.5}}, {"region": {"xmin": 7.5}, "velocity": [0.1, 0], "ramp_steps": 3}],
    }
    assert main(["run", str(_write(tmp_path, base, "poly.toml")), "--out", str(tmp_path / "p"), "--no-figures"]) == 0
    astm = dict(base, name="bone", shape={"kind": "astm", "type": "V", "scale": 1.0})
    astm["leaders"] = [{"region": {"xmax": 5}}, {"region": {"xmin": 58}, "velocity": [0.1, 0], "ramp_steps": 3}]
    assert main(["run", str(_write(tmp_path, astm, "bone.toml")), "--out", str(tmp_path / "b"), "--no-figures"]) == 0


@pytest.mark.parametrize("mutation", [("shape",), ("leaders",)])
def test_required_tables(tmp_path, capsys, mutation):
    data = {"name": "x", "shape": {"kind": "rectangle", "width": 4, "height": 4},
            "leaders": [{"region": {"xmax": 0.5}}]}
    del data[mutation[0]]
    assert main(["run", str(_write(tmp_path, data)), "--out", str(tmp_path / "o")]) == 2
    assert f"{mutation[0]} = (missing)" in capsys.readouterr().err
