import json

import meshio
import numpy as np
import pytest

from pbd_vs_fem.fem import cli_run, solve_case
from pbd_vs_fem.fem.output import write_vtu

from fem_cases import rectangle_case


@pytest.mark.vector_figures
@pytest.mark.parametrize("model", ["linear", "neo-hookean"])
def test_cli_run_writes_vtu_and_figure(tmp_path, model):
    case = rectangle_case()
    out = tmp_path / "out"
    summary = cli_run(case.with_fem(model=model, nu=0.3, order=2, h=2.0, plane="stress"), out)
    assert sorted(p.name for p in out.iterdir()) == [".pbd-vs-fem", "fem.pdf", "fem.png", "fem.vtu"]  # no temporaries left
    json.dumps(summary)  # plain numbers and strings
    assert summary["n_dofs"] > 0 and summary["strain_energy"] > 0
    assert set(summary["reactions"]) == {"left", "right"}
    assert (summary["load_steps"] > 0) == (model == "neo-hookean")
    m = meshio.read(out / "fem.vtu")
    for key, width in (("displacement", 3), ("stress", 9)):
        assert m.point_data[key].shape == (len(m.points), width)
    for key in ("strain_energy_density", "stress_xx", "stress_yy", "stress_xy", "stress_zz"):
        assert m.point_data[key].shape == (len(m.points),)
    # ParaView's convention: reference points, displacement as point data
    sol = solve_case(case.with_fem(model=model, nu=0.3, order=2, h=2.0, plane="stress"))
    assert np.allclose(m.points[:, :2], sol.mesh.p.T) and np.all(m.points[:, 2] == 0)
    assert np.allclose(m.point_data["displacement"][:, :2], sol.vertex_displacement())
    s = sol.stress_at_nodes()
    assert np.allclose(np.column_stack([m.point_data[f"stress_{c}"] for c in ("xx", "yy", "xy")]), s)
    T = m.point_data["stress"].reshape(-1, 3, 3)
    assert np.allclose(T, T.transpose(0, 2, 1)) and np.allclose(T[:, 0, 1], s[:, 2])
    assert np.all(m.point_data["stress_zz"] == 0)  # plane stress
    assert (out / "fem.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_cli_run_settings_default_to_the_case(tmp_path):
    case = rectangle_case(order=1, h=2.5, nu=0.2)
    s = cli_run(case, tmp_path)
    assert (s["order"], s["h"], s["nu"], s["model"], s["plane"]) == (1, 2.5, 0.2, "linear", "stress")


def test_cli_run_bad_input_writes_nothing(tmp_path):
    out = tmp_path / "out"
    with pytest.raises(ValueError, match="accepted: 1 or 2|order must be 1 or 2"):
        cli_run(rectangle_case().with_fem(model="linear", nu=0.3, order=5, h=2.0, plane="stress"), out)
    assert not out.exists()


def test_failed_write_leaves_nothing(tmp_path, monkeypatch):
    sol = solve_case(rectangle_case().with_fem(h=2.5, order=1))

    def boom(*a, **k):
        raise OSError("disk full")

    monkeypatch.setattr(meshio, "write", boom)
    with pytest.raises(OSError):
        write_vtu(sol, tmp_path / "fem.vtu")
    assert list(tmp_path.iterdir()) == []


def test_plane_strain_vtu_carries_the_out_of_plane_stress(tmp_path):
    sol = solve_case(rectangle_case().with_fem(h=2.5, order=1, nu=0.25, plane="strain"))
    m = meshio.read(write_vtu(sol, tmp_path / "fem.vtu"))
    pd = m.point_data
    assert np.allclose(pd["stress_zz"], 0.25 * (pd["stress_xx"] + pd["stress_yy"]))
    assert np.allclose(pd["stress"][:, 8], pd["stress_zz"])
