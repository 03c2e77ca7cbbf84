import json

import meshio
import numpy as np
import pytest

from pbd_vs_fem.fem import cli_run, solve_case
from pbd_vs_fem.fem.output import write_vtu

from fem_cases import rectangle_case


@pytest.mark.parametrize("model", ["linear", "neo-hookean"])
def test_cli_run_writes_vtu_and_figure(tmp_path, model):
    case = rectangle_case()
    out = tmp_path / "out"
    summary = cli_run(case, out, model=model, nu=0.3, order=2, h=2.0, plane="stress")
    assert sorted(p.name for p in out.iterdir()) == [".pbd-vs-fem", "fem.png", "fem.vtu"]  # no temporaries left
    json.dumps(summary)  # plain numbers and strings
    assert summary["n_dofs"] > 0 and summary["strain_energy"] > 0
    assert set(summary["reactions"]) == {"left", "right"}
    assert (summary["load_steps"] > 0) == (model == "neo-hookean")
    m = meshio.read(out / "fem.vtu")
    for key, width in (("displacement", 3), ("stress", 3)):
        assert m.point_data[key].shape == (len(m.points), width)
    assert m.point_data["strain_energy_density"].shape == (len(m.points),)
    # the points are the deformed configuration
    assert np.allclose(m.points, m.point_data["reference"] + m.point_data["displacement"])
    assert (out / "fem.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_cli_run_settings_default_to_the_case(tmp_path):
    case = rectangle_case(order=1, h=2.5, nu=0.2)
    s = cli_run(case, tmp_path)
    assert (s["order"], s["h"], s["nu"], s["model"], s["plane"]) == (1, 2.5, 0.2, "linear", "stress")


def test_cli_run_bad_input_writes_nothing(tmp_path):
    out = tmp_path / "out"
    with pytest.raises(ValueError, match="accepted: 1 or 2|order must be 1 or 2"):
        cli_run(rectangle_case(), out, model="linear", nu=0.3, order=5, h=2.0, plane="stress")
    assert not out.exists()


def test_failed_write_leaves_nothing(tmp_path, monkeypatch):
    sol = solve_case(rectangle_case(), h=2.5, order=1)

    def boom(*a, **k):
        raise OSError("disk full")

    monkeypatch.setattr(meshio, "write", boom)
    with pytest.raises(OSError):
        write_vtu(sol, tmp_path / "fem.vtu")
    assert list(tmp_path.iterdir()) == []
