"""`compare`, `calibrate` and `report` end to end, in-process, and bad input."""

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from pbd_vs_fem.cli import main
from pbd_vs_fem.comparisons.outputs.report import load_calibration
from pbd_vs_fem.comparisons.studies import calibration as cal


def _csv_rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


@pytest.mark.vector_figures
def test_compare_writes_metrics_tables_and_figures(tmp_path, capsys):
    out = tmp_path / "shear"
    assert main(["compare", "shear_square", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "error RMS / d" in printed and "nu_fit" in printed
    # strict JSON: undefined numbers are null, never NaN or Infinity
    m = json.loads((out / "metrics.json").read_text(), parse_constant=lambda c: pytest.fail(f"{c} in metrics.json"))
    for k in ("case", "n_sites", "fem_model", "fem_dofs", "error_rms", "error_max", "nu_gauge_pbd",
              "nu_gauge_fem", "nu_fit", "error_rms_at_fit", "pbd_seconds", "fem_seconds"):
        assert k in m
    assert isinstance(m["error_rms"], float) and isinstance(m["fem_dofs"], int)
    for f in ("comparison.csv", "comparison.md", "overlay.png", "error_map.png", "nu_fit_curve.png", "lag_curve.png",
              "overlay.pdf", "error_map.pdf", "nu_fit_curve.pdf", "lag_curve.pdf"):
        assert (out / f).stat().st_size > 0, f
    rows = _csv_rows(out / "comparison.csv")
    assert {r["key"]: r["value"] for r in rows}["case"] == "shear_square"


def test_compare_astm_square_the_main_job(tmp_path, capsys, monkeypatch):
    from functools import partial

    from pbd_vs_fem.comparisons.outputs import comparison

    # its metrics; the figures `compare` writes are checked on shear_square above
    monkeypatch.setattr(comparison, "write_comparison", partial(comparison.write_comparison, figures=False))
    monkeypatch.setenv("PBD_VS_FEM_PAINTERS", "0")  # no figures at all: none drawn by painters either
    out = tmp_path / "astm"
    assert main(["compare", "astm_square", "--out", str(out)]) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["pbd_state"] == "exact equilibrium" and m["fem_model"] == "linear"
    assert m["lag_final_step"] == 2650
    # the barycentre rule: no lateral contraction, a nu = 0 continuum
    assert abs(m["nu_gauge_pbd"]) < 1e-9 and abs(m["nu_fit"]) < 0.01
    assert m["error_rms_at_fit"] < m["error_rms"]
    # README: PE1 / W along the history, FEM clamped on the leader columns
    assert m["energy_ratio_mean"] == pytest.approx(4.06, abs=5e-3) and m["fem_clamp"] == "sites"


NEO_TINY = """
name = "neo_tiny"
steps = 10
[shape]
kind = "rectangle"
width = 6
height = 3
[[leaders]]
region = {xmax = 0.5}
[[leaders]]
region = {xmin = 5.5}
velocity = [0.02, 0]
ramp_steps = 5
[fem]
model = "neo-hookean"
order = 1
h = 1.0
"""


def test_compare_neo_hookean_says_each_stage_and_newton_solve_on_stderr(tmp_path, capsys, monkeypatch):
    import re
    from functools import partial

    from pbd_vs_fem.comparisons.outputs import comparison

    # the progress lines are the subject, not the figures (drawn by the other compare tests)
    monkeypatch.setattr(comparison, "write_comparison", partial(comparison.write_comparison, figures=False))
    monkeypatch.setenv("PBD_VS_FEM_PAINTERS", "0")  # no figures at all: none drawn by painters either
    p = tmp_path / "neo.toml"
    p.write_text(NEO_TINY)
    out = tmp_path / "neo"
    assert main(["compare", str(p), "--out", str(out)]) == 0
    cap = capsys.readouterr()
    err = cap.err.strip().splitlines()
    assert err[0] == "compare: neo-hookean FEM solves by Newton with load steps (about twice the linear compare's time); progress on stderr"
    stamped = [re.fullmatch(r"\[ *(\d+\.\d) s\] (.+)", line) for line in err[1:]]
    assert all(stamped), err
    times = [float(m.group(1)) for m in stamped]
    assert times == sorted(times)
    said = [m.group(2) for m in stamped]
    m = json.loads((out / "metrics.json").read_text())
    first = re.fullmatch(r"PBD exact equilibrium: (\d+) sites; FEM neo-hookean P1 h = 1 \.\.\.", said[0])
    assert first and int(first.group(1)) > m["n_sites"]  # all sites; the metrics count the followers
    assert said[1] == f"FEM solved ({m['fem_dofs']} DOFs); fitting ν ..."
    newton = [line for line in said if line.startswith("  Newton solve ")]
    assert newton, said
    assert [int(line.split()[2]) for line in newton] == list(range(1, len(newton) + 1))
    assert said[-1] == f"ν_fit = {m['nu_fit']:.4g} after {len(newton)} FEM solves; load history ..."
    assert "neo_tiny" in cap.out and "neo-hookean" in cap.out  # the table still goes to stdout
    assert not (out / "overlay.png").exists()


def test_calibrate_quick_writes_and_resumes(tmp_path, capsys, monkeypatch):
    out = tmp_path / "cal"
    assert main(["calibrate", "--quick", "--out", str(out), "--jobs", "1"]) == 0
    rows = _csv_rows(out / "calibration.csv")
    configs = cal.sweep(quick=True)
    assert len(rows) == 3 * len(configs)
    assert (out / "calibration.md").read_text().count("| square |") >= 3
    sq = {r["load"]: r for r in rows if r["lattice"] == "square" and r["rule"] == "barycentre"}
    assert abs(float(sq["tension_x"]["nu_fit"])) < 1e-3 and float(sq["tension_x"]["error_rms_at_fit"]) < 1e-9
    # interrupt: drop the last configuration's rows (and leave a partial one)
    keep = rows[:-3] + rows[-3:-2]
    with open(out / "calibration.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(keep)
    calls = []
    real = cal.run_config
    monkeypatch.setattr(cal, "run_config", lambda c, s: calls.append(c) or real(c, s))
    assert main(["calibrate", "--quick", "--out", str(out), "--jobs", "1"]) == 0
    assert calls == [configs[-1]]
    again = _csv_rows(out / "calibration.csv")
    assert [(r["lattice"], r["rule"], r["load"]) for r in again] == [(r["lattice"], r["rule"], r["load"]) for r in rows]


def test_calibrate_on_a_process_pool(tmp_path):
    res = cal.calibrate(tmp_path, quick=True, jobs=2, configs=cal.sweep(quick=True)[:2], progress=False)
    assert res.computed == 2 and len(res.rows) == 6
    assert all(r["status"] == "ok" for r in res.rows)


def test_calibrate_on_a_dask_cluster(tmp_path):
    import distributed  # a test dependency: the sweep must run on Dask
    # a threaded worker in this process: the tasks run off the main thread
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None) as cl:
        res = cal.calibrate(tmp_path, quick=True, scheduler=cl.scheduler_address,
                            configs=cal.sweep(quick=True)[:1], progress=False)
    assert res.computed == 1 and [r["load"] for r in res.rows] == list(cal.LOADS)
    assert all(r["status"] == "ok" for r in res.rows), res.rows[0]["status"]
    local = cal.run_config(cal.sweep(quick=True)[0], cal.Specimen(cal.QUICK_SIDE, cal.QUICK_SIDE))
    assert np.isclose(res.rows[0]["nu_fit"], local[0]["nu_fit"], atol=1e-12)


@pytest.mark.xdist_group("quick_report")
def test_report_quick(tmp_path, quick_report, monkeypatch, reusing_quick_report_comparisons):
    out = quick_report
    html = (out / "report.html").read_text()
    md = (out / "report.md").read_text()
    assert html.count("data:image/png;base64,") >= 10
    for needle in ("Calibration", "astm_square", "step 2650", "step 10000", "exact equilibrium", "equal accuracy",
                   "Reproducing the paper's figures", "Claims no reading reproduces"):
        assert needle in md, needle
    # the calibration it wrote can be reused
    rows, source = load_calibration(out / "calibration")
    assert len(rows) == 3 * len(cal.sweep(quick=True)) and "read from" in source
    # and a user's case file can be reported beside a catalogue case (the
    # sections that do not depend on the cases, and the figures, built and
    # checked above, are left out of this second report)
    from functools import partial

    from pbd_vs_fem.comparisons.outputs import report, reproduction_command
    from pbd_vs_fem.comparisons.studies import refinement

    monkeypatch.setattr(report, "write_comparison", partial(report.write_comparison, figures=False))
    monkeypatch.setattr(report, "paper_like_figures", lambda *a: [])
    # astm_square as the quick report above compared it (the same call, the same result)
    monkeypatch.setattr(report, "compare_case", reusing_quick_report_comparisons(report.compare_case))

    real_relaxation = report.relaxation_run
    monkeypatch.setattr(report, "relaxation_run", lambda case, **kw: real_relaxation(case, steps=10, every=5, extra=()))
    monkeypatch.setattr(report, "_relaxation_section", lambda *a: ([], None))
    monkeypatch.setattr(report, "_cost_section", lambda *a: ([], None))
    monkeypatch.setattr(refinement, "report_section", lambda *a: None)
    monkeypatch.setattr(reproduction_command, "report_section", lambda *a, **k: None)
    example = Path(__file__).resolve().parents[2] / "docs" / "examples" / "notched_strip.toml"
    out2 = tmp_path / "rep2"
    argv = ["report", "--quick", "--out", str(out2), "--calibration", str(out / "calibration"),
            "--case", str(example), "--case", "astm_square"]
    assert main(argv) == 0
    md2 = (out2 / "report.md").read_text()
    assert "notched_strip" in md2 and "astm_square" in md2 and "shear_square" not in md2
    assert (out2 / "cases" / "notched_strip" / "metrics.json").exists()


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["compare", "no_such_case"], "unknown case"),
        (["compare", "shear_square", "--nu", "1.5"], "--nu"),
        (["compare", "shear_square", "--model", "elastic"], "--model"),
        (["compare", "shear_square", "--plane", "strain", "--nu", "0.7"], "plane strain"),
        (["compare", "shear_square", "--h", "-1"], "--h"),
        (["calibrate", "--out", "X", "--jobs", "0"], "--jobs"),
        (["calibrate", "--out", "X", "--case", "astm_square"], "rectangular"),
        (["report", "--out", "X", "--calibration", "nowhere"], "calibration"),
    ],
)
def test_bad_input_gives_status_2_and_one_line(tmp_path, capsys, argv, needle):
    argv = [a if a != "X" else str(tmp_path / "x") for a in argv]
    if argv[0] == "compare":
        argv += ["--out", str(tmp_path / "x")]
    if argv[0] == "report" and "nowhere" in argv:
        argv[argv.index("nowhere")] = str(tmp_path / "nowhere")
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and needle in err[0], err
    assert not (tmp_path / "x").exists()  # nothing half-written


def test_an_interrupted_sweep_keeps_its_finished_rows_and_resumes(tmp_path, monkeypatch):
    configs = cal.sweep(quick=True)
    real = cal.run_config
    done = []

    def flaky(c, s):
        if len(done) == 2:
            raise KeyboardInterrupt
        done.append(c)
        return real(c, s)

    monkeypatch.setattr(cal, "run_config", flaky)
    with pytest.raises(KeyboardInterrupt):
        cal.calibrate(tmp_path, quick=True, jobs=1, progress=False)
    rows = _csv_rows(tmp_path / "calibration.csv")
    assert len(rows) == 6 and {r["lattice"] + r["rule"] for r in rows} == {c.lattice + c.rule for c in configs[:2]}
    monkeypatch.setattr(cal, "run_config", real)
    res = cal.calibrate(tmp_path, quick=True, jobs=1, progress=False)
    assert (res.computed, res.skipped, len(res.rows)) == (len(configs) - 2, 2, 3 * len(configs))


@pytest.mark.skipif(not __import__("pbd_vs_fem.fast.painters").fast.painters.available(), reason="needs painters (Linux)")
def test_compare_with_painters_writes_what_one_process_writes(tmp_path, strip_case, monkeypatch):
    """Every figure drawn by the painter's processes (those of the state at
    ν and the lag curve while this process fits ν): the same files as
    drawn here, and none of them drawn here."""
    import os

    from pbd_vs_fem import figures
    from pbd_vs_fem.fast import painters
    from pbd_vs_fem.comparisons.measures import engines
    from pbd_vs_fem.comparisons.outputs import comparison

    case = strip_case(width=16.0, height=4.0, h=2.0)
    monkeypatch.setattr(figures, "DPI", 50)  # both runs alike: the same files is the subject, not their resolution
    # every run cold (the FEM caches' reuse would change round-off, not the files' content)
    monkeypatch.setattr(comparison, "compare_case", lambda *a, _c=comparison.compare_case, **k: (engines.fem_clear_caches(), _c(*a, **k))[1])
    comparison.compare_case_cli(case, tmp_path / "one")
    parent = os.getpid()
    real = figures.save
    drawn_here = []

    def save(fig, path, **kw):
        if os.getpid() == parent:
            drawn_here.append(path.name)
        return real(fig, path, **kw)

    monkeypatch.setattr(figures, "save", save)
    submitted = []

    class Recording(painters.Painters):
        def submit(self, draw, data, path, **kw):
            submitted.append(path.name)
            return super().submit(draw, data, path, **kw)

    p = Recording(warm=("pbd_vs_fem.comparisons.outputs.plots",))
    comparison.compare_case_cli(case, tmp_path / "two", painters=p)
    assert drawn_here == []  # the painter drew them
    assert submitted == ["overlay.png", "error_map.png", "lag_curve.png", "nu_fit_curve.png"]  # the ν curve right after the fit
    names = sorted(q.name for q in (tmp_path / "one").iterdir())
    assert sorted(q.name for q in (tmp_path / "two").iterdir()) == names
    assert {"overlay.png", "nu_fit_curve.png", "lag_curve.png", "metrics.json"} <= set(names)
    for name in names:
        if name.endswith(".png"):
            assert (tmp_path / "one" / name).read_bytes() == (tmp_path / "two" / name).read_bytes(), name
    m1, m2 = (json.loads((tmp_path / d / "metrics.json").read_text()) for d in ("one", "two"))
    assert {k: v for k, v in m1.items() if "seconds" not in k} == {k: v for k, v in m2.items() if "seconds" not in k}
    assert not p._dir.exists()  # the jobs' data removed


@pytest.mark.skipif(not __import__("pbd_vs_fem.fast.painters").fast.painters.available(), reason="needs painters (Linux)")
def test_compare_failing_after_the_first_figures_stops_the_painter_and_leaves_nothing(tmp_path, strip_case, monkeypatch):
    import os

    from pbd_vs_fem.fast import painters
    from pbd_vs_fem.comparisons.outputs import comparison
    from pbd_vs_fem.comparisons.studies import compare

    def broken(*a, **k):
        raise ValueError("the energy scale failed")

    monkeypatch.setattr(compare, "_energy_history", broken)  # after the figures at ν were sent
    p = painters.Painters(warm=("pbd_vs_fem.comparisons.outputs.plots",))
    pid = p._pid
    with pytest.raises(ValueError, match="energy scale"):
        comparison.compare_case_cli(strip_case(width=16.0, height=4.0, h=2.0), tmp_path / "o", painters=p)
    # the state at ν, the lag curve and the ν curve were sent before the energy scale
    assert [j[3].name for j in p.jobs.values()] == ["overlay.png", "error_map.png", "lag_curve.png", "nu_fit_curve.png"]
    assert not list(tmp_path.iterdir())
    with pytest.raises(ChildProcessError):  # the painter was stopped and waited for
        os.waitpid(pid, os.WNOHANG)
    assert not p._dir.exists()
