"""pbd_vs_fem.painters: figures drawn by forked processes are the files this
process would write; a failing or killed painter loses no figure and
leaves nothing behind."""

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from pbd_vs_fem import figures
from pbd_vs_fem.fast import painters

pytestmark = pytest.mark.skipif(not painters.available(), reason="painters need fork (Linux)")
ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(autouse=True)
def scratch(tmp_path, monkeypatch):
    """The temporary directory the painters' job data go to: empty again
    once they are finished or cancelled."""
    import tempfile

    d = tmp_path / "scratch"
    d.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(d))
    return d


def _painter_processes():
    """This process's children: the painter and the copies drawing its jobs."""
    import psutil

    return psutil.Process().children(recursive=True)


def draw_line(d):
    fig, ax = figures.figure(figsize=(2.0, 1.5))
    ax.plot(d["x"], d["y"], label=d["label"])
    ax.set_title(d["label"])
    return fig


def draw_fails_in_painter(d):
    if os.getpid() != d["parent"]:
        raise RuntimeError("only in the painter")
    return draw_line(d)


def draw_always_fails(d):
    raise RuntimeError("a broken figure")


def draw_slowly(d):
    time.sleep(d["seconds"])
    return draw_line(d)


def _data(k, **extra):
    return {"x": [0.0, 1.0, 2.0], "y": [0.0, k, 1.0], "label": f"line {k} ν", **extra}


def test_painted_files_are_the_ones_drawn_here(tmp_path, scratch):
    p = painters.Painters()
    for k in range(3):
        p.submit(draw_line, _data(k), tmp_path / "a" / f"f{k}.png", dpi=60)
    p.submit(f"{__name__}:draw_line",
             _data(3), tmp_path / "a" / "f3.png", dpi=60)  # by name
    got = p.finish()
    assert got == [tmp_path / "a" / f"f{k}.png" for k in range(4)]
    assert list(scratch.iterdir()) == []
    for k in range(4):
        ref = figures.save(draw_line(_data(k)), tmp_path / "b" / f"f{k}.png", dpi=60)
        assert got[k].read_bytes() == ref.read_bytes()


def test_vector_copies_come_from_the_painter_unless_raster_only(tmp_path):
    p = painters.Painters()
    p.submit(draw_line, _data(1), tmp_path / "v.png", dpi=40, vector=True)
    with figures.raster_only():
        p.submit(draw_line, _data(2), tmp_path / "r.png", dpi=40)
    p.finish()
    assert (tmp_path / "v.pdf").read_bytes().startswith(b"%PDF")
    assert (tmp_path / "r.png").exists() and not (tmp_path / "r.pdf").exists()


def test_a_job_failing_in_the_painter_is_drawn_here_and_a_broken_one_raises_here(tmp_path, scratch):
    p = painters.Painters()
    p.submit(draw_fails_in_painter, _data(1, parent=os.getpid()), tmp_path / "c.png", dpi=40)
    p.submit(draw_line, _data(2), tmp_path / "d.png", dpi=40)
    assert [q.exists() for q in p.finish()] == [True, True]
    assert list(p.failed) == [0] and "only in the painter" in p.failed[0]
    p = painters.Painters()
    p.submit(draw_always_fails, _data(1), tmp_path / "e.png", dpi=40)
    with pytest.raises(RuntimeError, match="a broken figure"):
        p.finish()
    assert list(scratch.iterdir()) == []


def test_a_dead_painter_loses_no_figure(tmp_path):
    p = painters.Painters()
    for proc in _painter_processes():
        proc.kill()
    p.submit(draw_line, _data(1), tmp_path / "g.png", dpi=40)
    assert p.finish()[0].exists()


def test_cancel_stops_the_painter_and_its_jobs(tmp_path, scratch):
    import psutil

    p = painters.Painters()
    p.submit(draw_slowly, _data(1, seconds=30.0), tmp_path / "h.png", dpi=40)
    for _ in range(60_000):  # the painter and the copy drawing the job (a guard against a hang, not a timing)
        if len(procs := _painter_processes()) >= 2:
            break
        time.sleep(0.01)
    assert len(procs) >= 2, procs
    p.cancel()  # the job, 30 s of sleep, is gone with the painter
    gone, alive = psutil.wait_procs(procs, timeout=30)
    assert alive == [] and _painter_processes() == []
    assert not (tmp_path / "h.png").exists() and list(scratch.iterdir()) == []


def test_switched_off_by_the_environment_or_the_load(monkeypatch):
    monkeypatch.setattr(painters, "idle_cores", lambda: 2.0)
    p = painters.start()
    assert p is not None
    p.finish()
    monkeypatch.setenv(painters.ENV, "0")
    assert painters.start() is None
    monkeypatch.delenv(painters.ENV)
    monkeypatch.setattr(painters, "idle_cores", lambda: painters.IDLE_CORES_MIN - 0.01)
    assert painters.start() is None
    monkeypatch.setenv(painters.ENV, "1")  # whatever the load
    p = painters.start()
    assert p is not None
    p.finish()


def test_the_painter_imports_no_engine():
    """What the painter imports to draw a comparison's figures: matplotlib,
    not the engines, scipy or scikit-fem (the command's process loads those
    meanwhile)."""
    code = ("import sys, pbd_vs_fem.comparisons.outputs.plots; "
            "print(' '.join(m for m in ('pbd_vs_fem.pbd', 'pbd_vs_fem.fem', 'pbd_vs_fem.comparisons.studies.compare', "
            "'scipy', 'skfem') if m in sys.modules))")
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True, env=env)
    assert out.stdout.strip() == ""
