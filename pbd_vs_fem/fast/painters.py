"""Figures drawn by forked processes while the work they show goes on.

A command that ends with figures spends much of its time importing
matplotlib and drawing: `pbd-vs-fem compare astm_square`, drawing in its
own process, about half (1.55 of 3.1 s, measured). `Painters` moves both off the
command's own path: started first, before the command imports anything
heavy, it forks one process, the painter, which imports matplotlib and
the drawing modules and draws a throwaway figure (fonts, image and PDF
writers loaded) while the command loads its case and computes. Each job
then is ``(draw, data, path)``: `draw` a module-level function (sent by
name) that turns `data` (plain arrays and strings) into a figure, saved
by `figures.save` to `path`. The painter forks a copy of itself per job,
at most `MAX_JOBS` at once, so the figures are drawn side by side on the
idle cores with matplotlib already loaded.

The files are `figures.save`'s, written where the job says (inside the
command's output directory under construction). `finish()` waits for
every job; a job the painter did not report done (it failed, or the
painter died) is drawn again in this process, so its error surfaces here
as it would without painters. `cancel()` stops the painter and its jobs.
Where processes cannot be forked (not Linux), with
``PBD_VS_FEM_PAINTERS=0``, or where other work already fills every core
(the 1-minute load leaves less than `IDLE_CORES_MIN` idle: a second
process then only competes for the same cores, and the painter's own
imports and warm-up are extra work) unless ``PBD_VS_FEM_PAINTERS=1``,
`start` returns None and callers draw in process; the files are the
same either way (tested).

The gain, measured (`pbd-vs-fem compare astm_square`, mesh cached, 7
alternated rounds on 2 cores at load 0.9-1.6): 1.83 s least, 2.56 s
median with painters against 3.62 s and 4.86 s drawing in process
(``PBD_VS_FEM_PAINTERS=0``), 1.98x and 1.90x. Drawing in process is the
reference twin: the tests compare its files with the painters'.
"""

from __future__ import annotations

import importlib
import io
import os
import pickle
import shutil
import signal
import struct
import sys
import tempfile
import traceback
from pathlib import Path

from .. import figures

#: Jobs the painter draws at once (the machine's cores, at most this).
MAX_JOBS = 2
#: `start` forks a painter only where the 1-minute load average leaves at
#: least this much of a core idle (``cores - load``): not where other work
#: already fills every core. Measured on 2 cores, `compare astm_square`
#: (the whole command, least of 4 alternated runs, mesh cached) took 1.96 s
#: with painters against 3.17 s without when nothing else ran, 2.14
#: against 3.04 s at load 2.2, and 4.66 against 3.58 s at load 3.1.
IDLE_CORES_MIN = 0.0
#: Environment variable: 0 draws every figure in the command's process, 1
#: starts painters whatever the load; unset, the load decides.
ENV = "PBD_VS_FEM_PAINTERS"
#: The longest error text a job reports (one atomic pipe write).
_MAX_REPORT = 3000
_HEADER = struct.Struct("<I")


def available() -> bool:
    """Whether `start` forks painters here: Linux (fork is safe there for a
    process that has started no threads yet) and not switched off by
    `ENV`."""
    return sys.platform.startswith("linux") and hasattr(os, "fork") and os.environ.get(ENV, "1") != "0"


def _cores() -> int:
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


def idle_cores() -> float:
    """The cores the 1-minute load average leaves idle (may be negative)."""
    try:
        return _cores() - os.getloadavg()[0]
    except OSError:  # no load average: count every core idle
        return float(_cores())


def start(warm=()) -> "Painters | None":
    """A started `Painters` (its painter importing the modules named in
    `warm`), or None where `available()` says no or the load leaves less
    than `IDLE_CORES_MIN` idle."""
    if not available() or (os.environ.get(ENV) != "1" and idle_cores() < IDLE_CORES_MIN):
        return None
    return Painters(warm=warm)


def _write_all(fd: int, data: bytes) -> None:
    view = memoryview(data)
    while view:
        view = view[os.write(fd, view):]


def _read_messages(fd: int):
    """Length-prefixed pickled messages from `fd` until end of file."""
    buf = b""
    while True:
        chunk = os.read(fd, 1 << 16)
        if not chunk:
            return
        buf += chunk
        while len(buf) >= _HEADER.size:
            (n,) = _HEADER.unpack_from(buf)
            if len(buf) < _HEADER.size + n:
                break
            yield pickle.loads(buf[_HEADER.size:_HEADER.size + n])
            buf = buf[_HEADER.size + n:]


def _message(obj) -> bytes:
    body = pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL)
    return _HEADER.pack(len(body)) + body


def _warm_up(modules) -> None:
    """Import matplotlib's drawing stack and `modules`, and draw one small
    figure with text to memory as PNG and PDF (fonts, Pillow, the PDF
    writer and its font subsetting loaded before the first real job)."""
    plt = figures.headless().pyplot  # matplotlib's import: the painter's, not the command's
    for name in modules:
        importlib.import_module(name)
    # no layout engine and no tight box: the draws alone load what the jobs need
    fig, ax = figures.figure(figsize=(2, 1.5), layout="none")
    ax.plot([0, 1], [0, 1], label="ν − 1")
    ax.set_title("warm-up 0123456789 ×⁻¹")
    ax.legend()
    with plt.rc_context(figures.RC):
        for fmt in ("png", figures.VECTOR):
            fig.savefig(io.BytesIO(), format=fmt, dpi=20, bbox_inches=fig.bbox_inches)
    plt.close(fig)


def resolve(draw):
    """`draw` itself, or the function a ``"module:function"`` string names."""
    if callable(draw):
        return draw
    module, _, name = str(draw).partition(":")
    return getattr(importlib.import_module(module), name)


def _draw_job(job, report_fd: int) -> None:
    """In a forked copy of the painter: draw and save one job, report it."""
    job_id, draw, data_file, path, kw = job
    figures._RASTER_ONLY.set(False)  # the job's `vector` decides
    try:
        with open(data_file, "rb") as f:
            data = pickle.load(f)
        figures.save(resolve(draw)(data), path, **kw)
        report = (job_id, None)
    except BaseException:  # reported; the command draws it again and raises there
        report = (job_id, traceback.format_exc()[-_MAX_REPORT:])
    os.write(report_fd, _message(report))  # one write below PIPE_BUF: atomic among the jobs


def _painter(jobs_fd: int, report_fd: int, warm, max_jobs: int) -> None:
    """The painter's life: warm up, then fork a copy per job read from
    `jobs_fd` (at most `max_jobs` at once) until end of file, then wait
    for the last copies."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    os.setpgid(0, 0)  # its jobs in its group: `cancel` stops them together
    try:
        _warm_up(warm)
    except Exception:  # noqa: BLE001 - the jobs fail then, and are drawn by the command
        pass
    running: set[int] = set()

    def reap(block: bool) -> None:
        while running:
            pid, _ = os.waitpid(-1, 0 if block else os.WNOHANG)
            if pid == 0:
                return
            running.discard(pid)
            block = False

    for job in _read_messages(jobs_fd):
        reap(block=False)
        while len(running) >= max_jobs:
            reap(block=True)
        pid = os.fork()
        if pid == 0:
            code = 1
            try:
                os.close(jobs_fd)
                _draw_job(job, report_fd)
                code = 0
            finally:
                os._exit(code)
        running.add(pid)
    while running:
        reap(block=True)


class Painters:
    """The painter process and the jobs sent to it; see the module
    docstring. Use `start()` (None where painters are not available)."""

    def __init__(self, warm=()):
        self.max_jobs = max(1, min(MAX_JOBS, _cores()))
        self._dir = Path(tempfile.mkdtemp(prefix="pbd-vs-fem-figures-"))
        self.jobs: dict[int, tuple] = {}
        self.failed: dict[int, str] = {}
        jobs_r, self._jobs_w = os.pipe()
        self._report_r, report_w = os.pipe()
        for stream in (sys.stdout, sys.stderr):
            stream.flush()
        pid = os.fork()
        if pid == 0:  # the painter: never returns, never runs this process's exit handlers
            code = 1
            try:
                os.close(self._jobs_w)
                os.close(self._report_r)
                _painter(jobs_r, report_w, tuple(warm), self.max_jobs)
                code = 0
            finally:
                os._exit(code)
        try:  # the painter's own group from now on, whichever process runs first
            os.setpgid(pid, pid)
        except OSError:
            pass
        os.close(jobs_r)
        os.close(report_w)
        self._pid = pid
        self._done: set[int] = set()

    def submit(self, draw, data, path, **kw) -> None:
        """Have `draw(data)` drawn and saved by `figures.save` to `path`
        (with `kw`). `draw` is a module-level function or its
        ``"module:function"`` name (this process need not import a module
        only the painter uses); `data` is pickled."""
        if self._pid is None:
            raise RuntimeError("these painters are finished")
            # within `figures.raster_only` here, the job's PNG alone (the painter
        # goes by the job's `vector`, not by its own state at the fork)
        kw.setdefault("vector", not figures._RASTER_ONLY.get())
        job_id = len(self.jobs)
        data_file = self._dir / f"{job_id}.pickle"
        with open(data_file, "wb") as f:
            pickle.dump(data, f, protocol=pickle.HIGHEST_PROTOCOL)
        job = (job_id, draw, str(data_file), Path(path), kw)
        self.jobs[job_id] = job
        try:
            _write_all(self._jobs_w, _message(job))
        except OSError:  # the painter is gone: `finish` draws this job here
            pass

    def _collect(self) -> None:
        """Read the jobs' reports until the painter and its jobs are done."""
        os.close(self._jobs_w)
        for job_id, error in _read_messages(self._report_r):
            if error is None:
                self._done.add(job_id)
            else:
                self.failed[job_id] = error
        os.close(self._report_r)
        os.waitpid(self._pid, 0)
        self._pid = None

    def finish(self) -> list[Path]:
        """Wait for every job; draw here the ones not reported done (an
        error raises here as it would without painters). Returns the PNG
        paths in the order the jobs were submitted."""
        try:
            if self._pid is not None:
                self._collect()
            for job_id, (_, draw, data_file, path, kw) in self.jobs.items():
                if job_id not in self._done:
                    with open(data_file, "rb") as f:
                        data = pickle.load(f)
                    figures.save(resolve(draw)(data), path, **kw)
        finally:
            self._cleanup()
        return [job[3] for job in self.jobs.values()]

    def cancel(self) -> None:
        """Stop the painter and every job it is drawing."""
        try:
            if self._pid is not None:
                try:
                    os.killpg(self._pid, signal.SIGKILL)
                except (ProcessLookupError, PermissionError):  # not yet in its own group
                    os.kill(self._pid, signal.SIGKILL)
                os.waitpid(self._pid, 0)
                self._pid = None
                for fd in (self._jobs_w, self._report_r):
                    try:
                        os.close(fd)
                    except OSError:
                        pass
        finally:
            self._cleanup()

    def _cleanup(self) -> None:
        shutil.rmtree(self._dir, ignore_errors=True)

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        if exc_type is not None:
            self.cancel()
        return False
