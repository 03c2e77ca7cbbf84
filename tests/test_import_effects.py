"""Importing the package changes nothing of the process's state."""

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _run(code: str) -> str:
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    env.pop("MPLBACKEND", None)
    return subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True, env=env).stdout.strip()


def test_importing_the_figure_code_leaves_the_backend_alone():
    code = ("import matplotlib; matplotlib.use('svg'); import pbd_vs_fem.comparisons.outputs.plots, pbd_vs_fem.pbd.plots, "
            "pbd_vs_fem.fem.plots; print(matplotlib.get_backend())")
    assert _run(code) == "svg"


def test_importing_io_does_not_touch_the_umask():
    code = ("import os; calls = []; real = os.umask; os.umask = lambda m: calls.append(m) or real(m); "
            "import pbd_vs_fem.io; print(len(calls))")
    assert _run(code) == "0"


def test_written_files_get_the_umask_mode(tmp_path):
    from pbd_vs_fem.io import write_text

    umask = os.umask(0o027)
    try:
        from pbd_vs_fem import io

        io._file_mode.cache_clear()
        p = write_text(tmp_path / "a.txt", "x")
    finally:
        os.umask(umask)
        io._file_mode.cache_clear()
    assert (p.stat().st_mode & 0o777) == 0o640
