"""An interrupt keeps both results: the finished output a command was
replacing stays as it was, and what the interrupted command had done is
written beside it (``OUT.partial``), marked partial (PARTIAL.txt, pbd.npz,
the .pvd, metrics.json); a run keeps the state it had reached, not only its
last saved step."""

import json
import os
import signal
import subprocess
import sys
import time
from functools import partial
from pathlib import Path

import numpy as np
import pytest

from pbd_vs_fem import pbd
from pbd_vs_fem.catalogue import CASES
from pbd_vs_fem.cli import main
from pbd_vs_fem.io import MARKER, PARTIAL

ROOT = Path(__file__).resolve().parents[1]


def _env(**kw):
    return dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""), **kw)


def _line(capsys) -> str:
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1, lines
    assert "Traceback" not in lines[0]
    return lines[0]


def _exact_positions(case, step: int) -> np.ndarray:
    """The positions of an uninterrupted run of `case` at `step`."""
    model = pbd.build_model(case)
    return pbd.run(model, steps=step, every=None).positions[-1]


# ------------------------------------------------------------------ run ---
def test_an_interrupted_rerun_keeps_the_finished_run_and_the_state_it_had_reached(tmp_path, capsys, monkeypatch):
    from pbd_vs_fem.pbd import engine

    out = tmp_path / "K"
    assert main(["run", "shear_square", "--out", str(out), "--steps", "20", "--every", "5", "--no-figures"]) == 0
    finished = (out / "pbd.npz").read_bytes()
    with np.load(out / "pbd.npz") as z:
        assert not z["partial"] and "stopped_at" not in z
    real = engine.Engine.advance

    def advance(self, u, o, t, disp=None):
        if t == 37:
            raise KeyboardInterrupt
        return real(self, u, o, t, disp)

    monkeypatch.setattr(engine.Engine, "advance", advance)
    capsys.readouterr()
    beside = tmp_path / "K.partial"
    for _ in range(2):  # a second interrupt replaces the partial, never the finished run
        assert main(["run", "shear_square", "--out", str(out), "--steps", "500", "--every", "10"]) == 130
        line = _line(capsys)
        assert f"steps 0..36 kept in {beside / 'pbd.npz'}, marked partial" in line
        assert f"finished run in {out} is kept" in line
        assert (out / "pbd.npz").read_bytes() == finished and not (out / PARTIAL).exists()
        assert "interrupted at step 36" in (beside / PARTIAL).read_text()
        with np.load(beside / "pbd.npz") as z:
            assert z["steps"].tolist() == [0, 2, 10, 20, 30, 36]  # 36: the state when it stopped
            assert z["partial"] and int(z["stopped_at"]) == 36 and "interrupted" in str(z["partial_reason"])
            np.testing.assert_array_equal(z["positions"][-1], _exact_positions(CASES["shear_square"], 36))
            assert np.isnan(z["pe2"][-1]).all() and np.isfinite(z["pe1"][-1]).all()  # no step 35 to measure PE2
        pvd = (beside / "pbd.pvd").read_text()
        assert "<!-- partial: interrupted at step 36" in pvd and 'timestep="36"' in pvd
    # a finished run leaves the partial beside it alone, and says it is there
    monkeypatch.setattr(engine.Engine, "advance", real)
    assert main(["run", "shear_square", "--out", str(out), "--steps", "20", "--no-figures"]) == 0
    assert capsys.readouterr().out.splitlines()[-1] == (f"  note: {beside} holds the partial result of an earlier "
                                                        "interrupted run; remove it when done with it")
    assert (beside / PARTIAL).is_file()
    monkeypatch.setattr(engine.Engine, "advance", advance)
    # into a new directory, or over a partial one, the partial goes where asked
    assert main(["run", "shear_square", "--out", str(beside), "--steps", "500", "--every", "10"]) == 130
    assert f"kept in {beside / 'pbd.npz'}" in _line(capsys)
    assert not (tmp_path / "K.partial.partial").exists()


def test_an_interrupt_inside_a_step_keeps_the_step_before_it_whole(tmp_path, capsys, monkeypatch):
    """Ctrl-C lands between two numpy calls of a step, after the leaders of
    the intermediate configuration were set: the state kept is the step
    before, leaders included, bit for bit."""
    from pbd_vs_fem.pbd import engine

    real, calls = engine._matvec, [0]

    def matvec(*a):
        calls[0] += 1
        if calls[0] == 301:
            raise KeyboardInterrupt
        return real(*a)

    monkeypatch.setattr(engine, "_matvec", matvec)
    out = tmp_path / "o"
    assert main(["run", "shear_square", "--out", str(out), "--steps", "90", "--every", "1000", "--no-figures"]) == 130
    assert f"kept in {out / 'pbd.npz'}" in _line(capsys)
    with np.load(out / "pbd.npz") as z:
        step = int(z["stopped_at"])
        assert z["steps"].tolist() == [0, 2, 45, step] and 45 < step < 85 and z["partial"]  # 2, 45: the figure's
        monkeypatch.setattr(engine, "_matvec", real)
        np.testing.assert_array_equal(z["positions"][-1], _exact_positions(CASES["shear_square"], step))


def test_a_fracture_run_interrupted_keeps_the_bonds_broken_by_the_step_it_reached(tmp_path, capsys, monkeypatch):
    from pbd_vs_fem.pbd import engine

    case = CASES["tensile_hexagonal_fracture"]
    model = pbd.build_model(case)
    full = pbd.run(model, steps=60, every=1)
    # a step into the fracture after which more bonds break: those the interrupted step broke are undone
    stop = int(np.flatnonzero(np.diff(full.broken) > 0)[1])
    assert 0 < full.broken[stop] < full.broken[stop + 1]
    real = engine.Engine.advance

    def advance(self, u, o, t, disp=None):
        n = real(self, u, o, t, disp)
        if t == stop + 1:
            raise KeyboardInterrupt  # after step stop + 1 broke its bonds: they are undone
        return n

    monkeypatch.setattr(engine.Engine, "advance", advance)
    out = tmp_path / "f"
    assert main(["run", case.name, "--out", str(out), "--steps", "60", "--every", "1000", "--no-figures"]) == 130
    with np.load(out / "pbd.npz") as z:
        assert int(z["stopped_at"]) == stop
        np.testing.assert_array_equal(z["positions"][-1], full.positions[stop])
        assert int(z["broken"][-1]) == int(full.broken[stop])


def test_a_run_interrupted_while_writing_keeps_its_whole_trajectory_beside_the_finished_one(tmp_path, capsys,
                                                                                            monkeypatch):
    from pbd_vs_fem.pbd import output

    out = tmp_path / "K"
    assert main(["run", "shear_square", "--out", str(out), "--steps", "20", "--no-figures"]) == 0
    finished = (out / "pbd.npz").read_bytes()
    capsys.readouterr()

    def vtu_interrupted(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(output, "write_vtu_series", vtu_interrupted)
    assert main(["run", "shear_square", "--out", str(out), "--steps", "40", "--no-figures"]) == 130
    line = _line(capsys)
    beside = tmp_path / "K.partial"
    assert line.startswith("pbd-vs-fem: interrupted; what was done is kept in ") and str(beside) in line
    assert (out / "pbd.npz").read_bytes() == finished
    with np.load(beside / "pbd.npz") as z:  # every step was computed: the trajectory is whole, the directory not
        assert z["steps"][-1] == 40 and not z["partial"]
    assert (beside / PARTIAL).is_file() and not (beside / "pbd.pvd").exists()


RUN = [sys.executable, "-m", "pbd_vs_fem.cli", "run", "shear_square", "--steps", "1000000000", "--every", "100000000",
       "--no-figures"]


@pytest.mark.parametrize("sig, status", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_real_signal_to_a_run_keeps_the_finished_run_and_the_state_it_reached(sig, status, tmp_path):
    out = tmp_path / "K"
    done = subprocess.run(RUN[:5] + ["--steps", "20", "--no-figures", "--out", str(out)], env=_env(),
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    finished = (out / "pbd.npz").read_bytes()
    p = subprocess.Popen(RUN + ["--out", str(out)], env=_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True)
    try:
        lock = tmp_path / ".K.lock"  # taken before any work: the command is in main, its handlers set
        deadline = time.monotonic() + 120
        while not lock.exists():
            assert p.poll() is None and time.monotonic() < deadline, p.stderr.read() if p.poll() is not None else ""
            time.sleep(0.05)
        time.sleep(3.0)  # the model built, the run stepping
        p.send_signal(sig)
        _, err = p.communicate(timeout=120)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == status, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    beside = tmp_path / "K.partial"
    assert f"kept in {beside / 'pbd.npz'}" in lines[0] and f"finished run in {out} is kept" in lines[0]
    assert (out / "pbd.npz").read_bytes() == finished
    with np.load(beside / "pbd.npz") as z:
        reached = int(z["stopped_at"])
        # the state reached, not a saved step: every 10^8 and the figure's steps are far behind it
        assert z["steps"].tolist() == [0, 2, 45, 85, 100, reached] and reached > 100, z["steps"]
        assert z["partial"] and np.isfinite(z["positions"]).all()
    assert (beside / MARKER).is_file() and (beside / PARTIAL).is_file()
    assert not list(tmp_path.glob(".K*"))  # no staging directory or lock left


# -------------------------------------------------------------- compare ---
def _no_figures(monkeypatch):
    from pbd_vs_fem.comparisons.outputs import comparison

    monkeypatch.setenv("PBD_VS_FEM_PAINTERS", "0")
    real = comparison.write_comparison
    monkeypatch.setattr(comparison, "write_comparison", partial(real, figures=False))
    return comparison, real


COMPARE = ["compare", "shear_square", "--h", "4", "--order", "1"]


def test_an_interrupted_compare_keeps_the_finished_one_and_its_metrics_beside_marked(tmp_path, capsys, monkeypatch):
    comparison, real = _no_figures(monkeypatch)
    out = tmp_path / "C"
    assert main([*COMPARE, "--out", str(out)]) == 0
    capsys.readouterr()
    finished = (out / "metrics.json").read_bytes()

    def written_then_interrupted(comp, into, **kw):
        real(comp, into, figures=False)
        raise KeyboardInterrupt  # while the figures are drawn

    monkeypatch.setattr(comparison, "write_comparison", written_then_interrupted)
    assert main([*COMPARE, "--out", str(out)]) == 130
    line = _line(capsys)
    beside = tmp_path / "C.partial"
    assert f"kept in {beside}, marked partial (PARTIAL.txt)" in line and f"finished output in {out} is kept" in line
    assert (out / "metrics.json").read_bytes() == finished and not (out / PARTIAL).exists()
    m = json.loads((beside / "metrics.json").read_text())
    assert m["partial"] is True and m["partial_reason"] == "interrupted"
    assert m["error_rms"] == json.loads(finished)["error_rms"]
    assert (beside / MARKER).is_file() and (beside / "comparison.csv").is_file()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["C", "C.partial"]


@pytest.mark.parametrize("painters", ["1", "0"])
def test_a_compare_interrupted_in_its_fit_keeps_the_error_measured_at_the_cases_nu(painters, tmp_path, capsys,
                                                                                   monkeypatch):
    """The state at the case's ν is handed out before the fit: an interrupt
    of the fit keeps its metrics, marked partial, with the figure painters
    (beside the figures drawn of it) or without them."""
    from pbd_vs_fem.comparisons.studies import compare

    monkeypatch.setenv("PBD_VS_FEM_PAINTERS", painters)
    out = tmp_path / "C"
    assert main([*COMPARE, "--out", str(out)]) == 0
    capsys.readouterr()
    finished = json.loads((out / "metrics.json").read_text())

    def interrupted(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(compare, "_fit", interrupted)
    assert main([*COMPARE, "--out", str(out)]) == 130
    assert f"kept in {tmp_path / 'C.partial'}" in _line(capsys)
    m = json.loads((tmp_path / "C.partial" / "metrics.json").read_text())
    assert m["partial"] is True and m["error_rms"] == finished["error_rms"] and "nu_fit" not in m
    assert json.loads((out / "metrics.json").read_text()) == finished


def test_a_compare_interrupted_before_it_wrote_anything_keeps_nothing(tmp_path, capsys, monkeypatch):
    from pbd_vs_fem.comparisons.studies import compare

    _no_figures(monkeypatch)

    def interrupted(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(compare, "_state_at_nu", interrupted)  # before the first state is measured
    assert main([*COMPARE, "--out", str(tmp_path / "C")]) == 130
    assert _line(capsys) == "pbd-vs-fem: interrupted"
    assert list(tmp_path.iterdir()) == []


# ------------------------------------------------------------ calibrate ---
def test_an_interrupted_calibration_keeps_its_rows_marked_partial_and_resumes(tmp_path, capsys, monkeypatch):
    from pbd_vs_fem.comparisons.studies import calibration as cal

    configs = cal.sweep(True)[:2]
    monkeypatch.setattr(cal, "sweep", lambda quick: configs)
    real = cal._executor_results

    def first_then_interrupted(tasks, jobs, scheduler):
        for item in real(tasks, jobs, scheduler):
            yield item
            raise KeyboardInterrupt

    monkeypatch.setattr(cal, "_executor_results", first_then_interrupted)
    out = tmp_path / "cal"
    assert main(["calibrate", "--quick", "--jobs", "1", "--out", str(out)]) == 130
    line = _line(capsys)
    assert "1 of 2 configurations kept" in line and f"{out} marked partial (PARTIAL.txt)" in line
    assert "1 of 2 configurations" in (out / PARTIAL).read_text()
    rows = (out / "calibration.csv").read_text().splitlines()
    assert len(rows) == 1 + len(cal.LOADS)
    monkeypatch.setattr(cal, "_executor_results", real)
    assert main(["calibrate", "--quick", "--jobs", "1", "--out", str(out)]) == 0
    assert "1 configurations computed, 1 already written" in capsys.readouterr().out
    assert not (out / PARTIAL).exists()  # finished: no longer partial
    again = (out / "calibration.csv").read_text().splitlines()
    def keys(lines):
        return {",".join(line.split(",")[:8]) for line in lines[1:]}  # lattice .. load, the rows' identity

    assert keys(rows) < keys(again) and len(again) == 1 + 2 * len(cal.LOADS)  # the kept rows, and the rest


def test_a_calibration_interrupted_before_its_first_row_leaves_nothing_and_says_so(tmp_path, capsys, monkeypatch):
    from pbd_vs_fem.comparisons.studies import calibration as cal

    def interrupted(tasks, jobs, scheduler):
        raise KeyboardInterrupt
        yield

    monkeypatch.setattr(cal, "_executor_results", interrupted)
    assert main(["calibrate", "--quick", "--jobs", "1", "--out", str(tmp_path / "cal")]) == 130
    assert _line(capsys) == ("pbd-vs-fem: calibration interrupted before its first configuration finished "
                             f"(0 of {len(cal.sweep(quick=True))}): nothing kept")
    assert list(tmp_path.iterdir()) == []


# --------------------------------------------------------------- report ---
def test_an_interrupted_report_keeps_the_finished_one_and_the_next_resumes_its_sweep(tmp_path, capsys, monkeypatch):
    from pbd_vs_fem.comparisons.outputs import report

    seen = []

    def fake(out, *, quick, calibration_dir, cases, jobs, progress, interrupt=False):
        table = out / "calibration" / "calibration.csv"
        seen.append(table.read_text() if table.exists() else None)
        table.parent.mkdir(exist_ok=True)
        table.write_text((seen[-1] or "lattice\n") + f"row {len(seen)}\n")
        if len(seen) == 2:
            raise KeyboardInterrupt
        (out / "report.md").write_text(f"report {len(seen)}\n")
        (out / "report.html").write_text(f"report {len(seen)}\n")
        return report.ReportResult(out / "report.html", out / "report.md", 0, 0.0)

    monkeypatch.setattr(report, "_report", fake)
    out = tmp_path / "R"
    assert main(["report", "--out", str(out)]) == 0
    capsys.readouterr()
    assert main(["report", "--out", str(out)]) == 130
    line = _line(capsys)
    beside = tmp_path / "R.partial"
    assert f"kept in {beside}" in line and f"finished output in {out} is kept" in line
    assert (out / "report.md").read_text() == "report 1\n"
    assert (beside / "calibration" / "calibration.csv").read_text() == "lattice\nrow 1\nrow 2\n"
    assert not (beside / "report.md").exists() and (beside / PARTIAL).is_file()
    # the next report resumes the sweep from the newest table: the partial's
    assert main(["report", "--out", str(out)]) == 0
    assert seen[2] == "lattice\nrow 1\nrow 2\n"
    assert (out / "report.md").read_text() == "report 3\n" and not (out / PARTIAL).exists()


# ------------------------------------------------------------ reproduce ---
def test_an_interrupted_reproduce_keeps_the_finished_one_and_what_it_had_written_beside(tmp_path, capsys, monkeypatch):
    from pbd_vs_fem.comparisons.outputs import reproduction_command as reproduction

    def study(into, **kw):
        (Path(into) / "thumbs").mkdir()
        (Path(into) / "thumbs" / "a.png").write_text(f"thumb of {kw['readings']}\n")
        if kw["readings"] == [("frame static", {"frame.rule": "static"})]:
            raise KeyboardInterrupt()
        (Path(into) / "reproduction.csv").write_text(f"rows of {kw['readings']}\n")
        return f"reproduce: wrote {Path(into) / 'reproduction.csv'}, .md and .html"

    monkeypatch.setattr(reproduction, "reproduce_cli", study)
    out = tmp_path / "r"
    assert main(["reproduce", "--out", str(out), "--readings", "default"]) == 0
    capsys.readouterr()
    first = (out / "thumbs" / "a.png").read_text()
    assert main(["reproduce", "--out", str(out), "--readings", "frame static"]) == 130
    line = _line(capsys)
    beside = tmp_path / "r.partial"
    assert f"kept in {beside}" in line and f"finished output in {out} is kept" in line
    assert (out / "thumbs" / "a.png").read_text() == first and (out / "reproduction.csv").is_file()
    assert "frame static" in (beside / "thumbs" / "a.png").read_text()
    assert (beside / PARTIAL).is_file() and not (beside / "reproduction.csv").exists()


def test_an_interrupt_message_names_the_kept_directory_not_the_hidden_staging(tmp_path, capsys, monkeypatch):
    from pbd_vs_fem.comparisons.outputs import reproduction_command as reproduction

    def study(into, **kw):
        (Path(into) / "reproduction.csv").write_text("half\n")
        raise KeyboardInterrupt(f"stopped with rows in {Path(into) / 'reproduction.csv'}")

    monkeypatch.setattr(reproduction, "reproduce_cli", study)
    out = tmp_path / "r"
    assert main(["reproduce", "--out", str(out), "--readings", "default"]) == 130
    line = _line(capsys)
    assert f"stopped with rows in {out / 'reproduction.csv'}" in line and ".part" not in line
    assert f"stopped with rows in {out / 'reproduction.csv'}" in (out / PARTIAL).read_text()


def test_a_run_clears_its_own_stale_staging_not_that_of_its_partial_beside(tmp_path, capsys):
    """A killed run leaves ``.K.<random>.part``; the next run into K removes
    it, but not ``.K.partial.<random>.part``, which a run writing K.partial
    (whose lock it does not hold) may be filling."""
    own, theirs = tmp_path / ".K.abcd_123.part", tmp_path / ".K.partial.abcd_123.part"
    own.mkdir()
    theirs.mkdir()
    assert main(["run", "shear_square", "--out", str(tmp_path / "K"), "--steps", "3", "--no-figures"]) == 0
    assert not own.exists() and theirs.is_dir()


# ------------------------------------------------------------------ fem ---
def test_an_interrupted_fem_keeps_the_finished_one_and_its_field_beside(tmp_path, capsys, monkeypatch):
    from pbd_vs_fem.fem import output

    out = tmp_path / "F"
    args = ["fem", "shear_square", "--h", "4", "--order", "1", "--out", str(out)]
    assert main(args) == 0
    capsys.readouterr()
    finished = (out / "fem.vtu").read_bytes()

    def drawing_interrupted(sol, path):
        raise KeyboardInterrupt  # the field written, the figure not

    monkeypatch.setattr(output, "write_figure", drawing_interrupted)
    assert main([*args[:-2], "--nu", "0.1", "--out", str(out)]) == 130
    line = _line(capsys)
    beside = tmp_path / "F.partial"
    assert f"kept in {beside}" in line and f"finished output in {out} is kept" in line
    assert (out / "fem.vtu").read_bytes() == finished and (out / "fem.png").is_file()
    assert (beside / "fem.vtu").read_bytes() != finished and not (beside / "fem.png").exists()
    assert (beside / PARTIAL).is_file()


@pytest.mark.parametrize("backend, hook, name", [("scipy", "_follower_rows", "shear_square"),
                                                 ("numba", "_lead_mask", "shear_square_fracture")])
def test_the_engine_hands_back_the_state_it_reached_on_either_path(backend, hook, name, monkeypatch):
    """`pbd.run` interrupted inside a step (the leaders of the intermediate
    configuration set, the followers not yet moved: `hook` is asked then)
    keeps the saved steps and the step before, bit for bit, on the scipy
    path and the fused kernels' alike."""
    if backend == "numba":
        pytest.importorskip("numba")
    from pbd_vs_fem.pbd import engine

    model = pbd.build_model(CASES[name])
    assert (engine.Engine(model, None, backend).kernel is not None) == (backend == "numba")
    whole = pbd.run(model, steps=36, every=None, backend=backend).positions[-1]
    real_advance, real_hook, step = engine.Engine.advance, getattr(engine.Engine, hook), [0]

    def advance(self, u, out, t, *a):
        step[0] = t
        return real_advance(self, u, out, t, *a)

    def interrupted(self, *a):
        if step[0] == 37:
            raise KeyboardInterrupt
        return real_hook(self, *a)

    monkeypatch.setattr(engine.Engine, "advance", advance)
    monkeypatch.setattr(engine.Engine, hook, interrupted)
    with pytest.raises(KeyboardInterrupt) as info:
        pbd.run(model, steps=100, every=10, backend=backend)
    partial = info.value.partial
    assert partial.steps.tolist() == [0, 10, 20, 30, 36] and partial.state.t == 36
    np.testing.assert_array_equal(partial.positions[-1], whole)


def test_an_error_inside_an_output_directory_names_the_final_path_not_the_staging_one(tmp_path):
    from pbd_vs_fem.io import output_directory

    with pytest.raises(ValueError) as info:
        with output_directory(tmp_path / "R") as tmp:
            raise ValueError(f"{tmp / 'calibration' / 'calibration.csv'} holds rows of another specimen")
    assert str(info.value) == f"{tmp_path / 'R' / 'calibration' / 'calibration.csv'} holds rows of another specimen"
    assert list(tmp_path.iterdir()) == []
