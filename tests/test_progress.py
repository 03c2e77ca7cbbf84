"""Progress where work takes more than about 2 s: one line per stage on
standard error, ``[  t s] what``, shown on a terminal only (or where
PBD_VS_FEM_PROGRESS=1 asks), so that pipes, files and tests stay quiet."""

import errno
import os
import pty
import re
import subprocess
import sys
from pathlib import Path

import pytest

from pbd_vs_fem.cli import main
from pbd_vs_fem.io import PROGRESS_ENV

ROOT = Path(__file__).resolve().parents[1]
STAMPED = re.compile(r"\[ *\d+\.\d s\] (.+)")


def _env(**kw):
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""),
               PBD_VS_FEM_PAINTERS="0", **kw)
    env.pop(PROGRESS_ENV, None)
    env.update(kw)
    return env


def _on_a_terminal(args, **env) -> tuple[int, str]:
    """Run the command with its standard error on a pseudo-terminal; its
    status and what the terminal showed."""
    master, slave = pty.openpty()
    p = subprocess.Popen([sys.executable, "-m", "pbd_vs_fem.cli", *map(str, args)], env=_env(**env),
                         stdout=subprocess.DEVNULL, stderr=slave, stdin=subprocess.DEVNULL)
    os.close(slave)
    seen = b""
    while True:
        try:
            chunk = os.read(master, 4096)
        except OSError as e:  # the terminal's other side has closed
            if e.errno != errno.EIO:
                raise
            break
        if not chunk:
            break
        seen += chunk
    os.close(master)
    return p.wait(timeout=300), seen.decode("utf-8", "replace").replace("\r\n", "\n")


def _stages(text: str) -> list[str]:
    return [m.group(1) for m in map(STAMPED.fullmatch, text.splitlines()) if m]


FEM = ["fem", "shear_square", "--h", "4", "--order", "1"]
COMPARE = ["compare", "shear_square", "--h", "4", "--order", "1"]


def test_a_terminal_sees_one_line_per_stage_of_fem_and_compare(tmp_path):
    status, seen = _on_a_terminal([*FEM, "--out", tmp_path / "f"])
    assert status == 0, seen
    assert _stages(seen) == ["meshing and solving shear_square: linear FEM, P1, h = 4"], seen
    status, seen = _on_a_terminal([*COMPARE, "--out", tmp_path / "c"])
    assert status == 0, seen
    stages = _stages(seen)
    assert stages[0].startswith("PBD exact equilibrium: ") and "FEM linear P1 h = 4" in stages[0], seen
    assert any(s.startswith("FEM solved (") and "fitting ν" in s for s in stages), stages
    assert any(s.startswith("ν_fit = ") for s in stages), stages


def test_a_terminal_told_no_progress_sees_none(tmp_path):
    status, seen = _on_a_terminal([*FEM, "--out", tmp_path / "f"], **{PROGRESS_ENV: "0"})
    assert status == 0 and _stages(seen) == [], seen


@pytest.mark.parametrize("args", [FEM, COMPARE])
def test_no_terminal_no_progress(args, tmp_path):
    done = subprocess.run([sys.executable, "-m", "pbd_vs_fem.cli", *args, "--out", str(tmp_path / "o")], env=_env(),
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert done.stderr == ""  # not a stage line, not a bar
    assert "shear_square" in done.stdout.splitlines()[0]  # the result still goes to standard output


def test_a_large_run_says_each_stage(tmp_path, capsys, monkeypatch):
    """The model build, the stepping, the writing and the VTU series (the
    sizes from which they are said, lowered to a small case's)."""
    from pbd_vs_fem.cli import run
    from pbd_vs_fem.pbd import output

    monkeypatch.setattr(run, "STAGE_SITES", 0)
    monkeypatch.setattr(output, "PROGRESS_POINTS", 0)
    monkeypatch.setenv(PROGRESS_ENV, "1")
    out = tmp_path / "r"
    assert main(["run", "shear_square", "--out", str(out), "--steps", "20", "--no-figures"]) == 0
    stages = _stages(capsys.readouterr().err)
    assert [s.split(" ")[0] for s in stages] == ["building", "stepping", "writing", "writing"], stages
    assert stages[0].startswith("building the PBD model of shear_square (about ")
    assert stages[1].endswith(" sites, 20 steps")
    assert stages[2] == f"writing 21 saved steps into {out}"
    assert re.fullmatch(r"writing 21 VTU files of [\d,]+ points", stages[3]), stages  # no hidden staging name
    assert main(["run", "shear_square", "--out", str(out), "--equilibrium", "--no-figures"]) == 0
    stages = _stages(capsys.readouterr().err)
    assert any(s.startswith("solving the fixed point of ") for s in stages), stages


def test_a_small_run_on_a_terminal_says_nothing_but_its_summary(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv(PROGRESS_ENV, "1")
    assert main(["run", "shear_square", "--out", str(tmp_path / "r"), "--steps", "20", "--no-figures"]) == 0
    assert capsys.readouterr().err == ""  # seconds of work, no stage to wait for
