"""Writing output files so that none is ever left half-written, and
saying what the work is doing.

Each file is written to a temporary name in its own directory and renamed
into place (`os.replace` is atomic on one file system): an interrupted run
leaves either the old file or the new one, never a torn one. A whole
output directory is built beside its place and swapped in
(`output_directory`); an interrupt keeps what was written as a partial
result, beside a finished output it does not replace (`partial_directory`,
`mark_partial`). Progress lines go through `logging` (`stage`), shown on a
terminal (`progress_to_stderr`).
"""

from __future__ import annotations

import contextlib
import ctypes
import errno
import fcntl
import functools
import glob
import json
import logging
import math
import os
import re
import shutil
import sys
import tempfile
import time
from pathlib import Path
from typing import Iterator

#: Default number of saved steps of a run (beside the figure's own steps):
#: enough for smooth time series of the tracked sites, small on disk.
DEFAULT_SAVES = 250


def default_every(steps: int) -> int:
    """Save every K-th step of a run so that about `DEFAULT_SAVES` steps are kept."""
    return max(1, math.ceil(steps / DEFAULT_SAVES))


@functools.lru_cache(maxsize=1)
def _file_mode() -> int:
    """The mode an ordinary open() gives a new file (mkstemp creates files
    readable by their owner only). The umask can only be read by setting
    it, so it is read once, when the first file is written."""
    umask = os.umask(0)
    os.umask(umask)
    return 0o666 & ~umask


@contextlib.contextmanager
def atomic_path(path) -> Iterator[Path]:
    """Yield a temporary path beside `path`; rename it to `path` on success.

    The temporary name keeps the file's suffix (some writers pick the format
    from it). On an exception the temporary file is removed and `path` is
    left as it was.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=".part" + path.suffix, dir=path.parent)
    os.close(fd)
    tmp = Path(tmp)
    try:
        yield tmp
        os.chmod(tmp, _file_mode())
        os.replace(tmp, path)
    except BaseException as e:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        if isinstance(e, OSError) and e.filename is not None and str(tmp) in str(e.filename):
            # name the file being written, not its hidden temporary
            raise OSError(e.errno, e.strerror, str(path)) from None
        raise


def write_text(path, text: str) -> Path:
    """Write `text` to `path` atomically."""
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return Path(path)


def write_json(path, data) -> Path:
    """Write `data` as indented JSON to `path` atomically."""
    return write_text(path, json.dumps(data, indent=2, sort_keys=False) + "\n")


# ------------------------------------------------ whole output directories ---
#: The file that marks a directory as written by this program: only such a
#: directory (or an empty one) is ever replaced.
MARKER = ".pbd-vs-fem"


class OutputError(ValueError):
    """An output directory that cannot be written; the message names the
    path and what to do."""


def describe_os_error(e: OSError, path=None, staging=None, target=None, verb: str | None = "write") -> str:
    """An OSError as one line: the path (never a hidden temporary's name),
    what went wrong in words, and what to do."""
    name = e.filename if e.filename is not None else path
    name = str(name) if name is not None else None
    if name is not None and staging is not None and target is not None:
        name = name.replace(str(staging), str(target))
    what = e.strerror or type(e).__name__
    advice = {
        errno.ENOSPC: "free space on that device or choose another --out",
        errno.EDQUOT: "free space in your quota or choose another --out",
        errno.EACCES: "choose a directory you may write to",
        errno.EPERM: "choose a directory you may write to",
        errno.EROFS: "choose a directory on a writable file system",
        errno.EEXIST: "remove it or choose another --out",
        errno.ENOTDIR: "a file stands where a directory is needed: remove it or choose another --out",
        errno.EISDIR: "a directory stands where a file is needed: remove it or choose another --out",
        errno.ENAMETOOLONG: "choose a shorter path",
    }.get(e.errno, "check the path and try again")
    head = " ".join(w for w in (f"cannot {verb}" if verb else None, name) if w)
    return f"{head}: {what.lower()}; {advice}" if head else f"{what.lower()}; {advice}"


def _exchange(a: Path, b: Path) -> bool:
    """Swap two directories in one atomic step (Linux renameat2
    RENAME_EXCHANGE); False where the system has no such call."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        fn = libc.renameat2
    except (OSError, AttributeError):
        return False
    AT_FDCWD, RENAME_EXCHANGE = -100, 2
    fn.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    if fn(AT_FDCWD, os.fsencode(a), AT_FDCWD, os.fsencode(b), RENAME_EXCHANGE) == 0:
        return True
    err = ctypes.get_errno()
    if err in (errno.ENOSYS, errno.EINVAL, getattr(errno, "ENOTSUP", errno.EINVAL)):
        return False
    raise OSError(err, os.strerror(err), str(b))


def _followed(path: Path) -> Path:
    """`path`, or the directory its symbolic link points to: the output
    lands in the link's target and the link stays. A link to nothing is
    refused, named as such."""
    if not path.is_symlink():
        return path
    target = Path(os.path.realpath(path))
    if not target.exists() and not target.is_symlink():
        raise OutputError(f"cannot write {path}: it is a symbolic link to {target}, which does not exist; "
                          "create the target, remove the link or choose another --out")
    return target


def check_output_target(path) -> Path:
    """Refuse, before any work, an output path that cannot become a whole
    output directory: an empty path, a file, a directory this program did
    not write (it would be replaced), a symbolic link to nothing, or a
    parent that cannot be written. Returns the directory to write: `path`,
    or the target of its symbolic link."""
    if path is None or str(path).strip() == "":
        raise OutputError("the output directory is empty; accepted: a directory path such as out/run1")
    path = Path(path)
    if path.name in ("", ".", ".."):
        raise OutputError(f"output directory {str(path)!r} names no directory of its own; accepted: a path "
                          "ending in a new or earlier output directory's name, such as out/run1")
    path = _followed(path)
    if path.exists() and not path.is_dir():
        raise OutputError(f"cannot write {path}: it is a file, not a directory; remove it or choose another --out")
    if path.is_dir() and not (path / MARKER).exists() and any(path.iterdir()):
        raise OutputError(
            f"{path} is a directory this program did not write, and its contents would be replaced; "
            "accepted: a new directory, an empty one or an earlier output directory"
        )
    parent = path.absolute().parent
    probe = parent
    while not probe.exists():
        probe = probe.parent
    if not probe.is_dir():
        raise OutputError(f"cannot write {path}: {probe} is a file, not a directory; choose another --out")
    if not os.access(probe, os.W_OK | os.X_OK):
        raise OutputError(f"cannot write {path}: {probe} is not writable; choose a directory you may write to")
    return path


#: The locks this process holds, by the output directory's absolute path:
#: a command that took its directory's lock before its work writes the
#: directory under that same lock.
_HELD: set[Path] = set()


@contextlib.contextmanager
def _lock(parent: Path, name: str, target: Path):
    key = parent / name
    if key in _HELD:
        yield
        return
    lock = parent / f".{name}.lock"
    while True:
        try:
            fd = os.open(lock, os.O_RDWR | os.O_CREAT, _file_mode())
        except OSError as e:  # the directory's own name, not its hidden lock file's
            raise OutputError(describe_os_error(OSError(e.errno, e.strerror, str(target)))) from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            raise OutputError(
                f"{target} is being written by another run; wait for it to finish or choose another --out"
            ) from None
        try:  # the file may have been unlinked by the run that held it
            same = os.fstat(fd).st_ino == os.stat(lock).st_ino
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)
    _HELD.add(key)
    try:
        yield
    finally:
        _HELD.discard(key)
        with contextlib.suppress(FileNotFoundError):
            os.unlink(lock)
        os.close(fd)


def _parent_of(path: Path) -> Path:
    parent = path.absolute().parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise OutputError(describe_os_error(e, parent)) from None
    return parent


@contextlib.contextmanager
def claim_output(path) -> Iterator[Path]:
    """Check output directory `path` and hold its lock, before any work:
    a second command into the same directory is refused at once, not
    after the first has computed everything. `output_directory` inside
    the block writes under the same lock. Yields the directory to write
    (`check_output_target`)."""
    path = check_output_target(path)
    with _lock(_parent_of(path), path.name, path):
        yield check_output_target(path)  # another run may have written it meanwhile


@contextlib.contextmanager
def lock_directory(path) -> Iterator[Path]:
    """Hold the lock of output directory `path` (created if missing): a
    second holder fails at once with an `OutputError`."""
    path = Path(path)
    if path.name in ("", ".", ".."):
        raise OutputError(f"output directory {str(path)!r} names no directory of its own; accepted: a path such as out/calibration")
    path = _followed(path)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise OutputError(describe_os_error(e, path)) from None
    parent = path.absolute().parent
    with _lock(parent, path.name, path):
        yield path


@contextlib.contextmanager
def output_directory(path, keep: tuple[str, ...] = ()) -> Iterator[Path]:
    """Build an output directory whole, or leave the old one as it was.

    Yields a hidden sibling directory to write into; on success it replaces
    `path` whole (an existing `path` -- which must be empty or an earlier
    output directory -- is discarded, so no file of an earlier run stays
    behind; a symbolic link at `path` stays, and its target is replaced).
    One run at a time may write a given `path`: a second one fails at once
    with an `OutputError` (`claim_output` takes that lock before the work).
    An exception, a kill or a full disk leaves `path` as it was; an OSError
    becomes an `OutputError` that names the file under its final name and
    says what to do. `keep` names files of the old directory copied into
    the new one first (a resumable table).
    """
    with claim_output(path) as path:
        parent = path.absolute().parent
        target = parent / path.name
        for stale in _stale_staging(parent, path.name):  # left by a killed run
            shutil.rmtree(stale, ignore_errors=True)
        staging = None
        try:
            staging = _staging(parent, path.name)
            for rel in keep:
                src = _newest(rel, target, partial_directory(target))
                if src is not None:
                    (staging / rel).parent.mkdir(parents=True, exist_ok=True)
                    shutil.copy2(src, staging / rel)
            yield staging
            _publish(staging, target)
            staging = None
        except KeyboardInterrupt as err:
            if staging is not None and any(staging.iterdir()):
                _keep_interrupted(err, staging, target)
                staging = None
            raise
        except ValueError as err:  # a message names the file by its final path, not the hidden staging one
            if staging is not None:
                err.args = _renamed(err.args, staging, target)
            raise
        except OSError as e:
            raise OutputError(describe_os_error(e, path, staging=staging, target=path)
                              + f"; {path} was left as it was") from None
        finally:
            if staging is not None:
                shutil.rmtree(staging, ignore_errors=True)


def _stale_staging(parent: Path, name: str) -> list[Path]:
    """The staging directories of output directory `name` (`_staging`'s
    names, ``.NAME.<8 random characters>.part``) -- not those of
    ``NAME.partial``, which ``.NAME.*.part`` would also match and another
    run may be writing."""
    pattern = re.compile(re.escape(f".{name}.") + r"[a-z0-9_]{8}\.part")
    return [p for p in parent.glob(f".{glob.escape(name)}.*.part") if pattern.fullmatch(p.name) and p.is_dir()]


def _staging(parent: Path, name: str) -> Path:
    """A new hidden directory beside the output directory `name`, to write into."""
    staging = Path(tempfile.mkdtemp(prefix=f".{name}.", suffix=".part", dir=parent))
    os.chmod(staging, _file_mode() | ((_file_mode() & 0o444) >> 2))  # rwx where rw-
    return staging


def _newest(rel: str, *dirs: Path) -> Path | None:
    """The most recently written file `rel` of `dirs` (a resumable table
    may have grown in an interrupted run's partial directory), or None."""
    found = [d / rel for d in dirs if (d / rel).is_file()]
    return max(found, key=lambda f: f.stat().st_mtime_ns) if found else None


def _publish(staging: Path, target: Path) -> None:
    """Mark `staging` as this program's and put it in `target`'s place in
    one step (the old `target`, if any, discarded)."""
    (staging / MARKER).write_text("written by pbd-vs-fem; the whole directory is replaced by the next run\n")
    if target.exists():
        if _exchange(staging, target):
            shutil.rmtree(staging, ignore_errors=True)
        else:
            old = Path(tempfile.mkdtemp(prefix=f".{target.name}.", suffix=".part", dir=target.parent))
            os.replace(target, old / "old")
            os.replace(staging, target)
            shutil.rmtree(old, ignore_errors=True)
    else:
        os.replace(staging, target)


# ------------------------------------------------ what an interrupt keeps ---
#: The file that marks an output directory as partial: the command was
#: interrupted (Ctrl-C, SIGTERM) or stopped, and the directory holds what
#: it had finished. A later run replaces a partial directory.
PARTIAL = "PARTIAL.txt"

#: The suffix of the directory beside a finished output where an
#: interrupted rerun keeps what it had done (`partial_directory`).
PARTIAL_SUFFIX = ".partial"


def partial_directory(path) -> Path:
    """Where the partial result of a command writing `path` goes: `path`
    itself, unless it holds a finished output (marked, not partial), which
    is kept; then beside it, ``PATH.partial``."""
    path = Path(path)
    finished = (path / MARKER).is_file() and not (path / PARTIAL).exists()
    return path.with_name(path.name + PARTIAL_SUFFIX) if finished else path


def mark_partial(directory, why: str) -> None:
    """Mark `directory` partial: `PARTIAL` says why, and a `metrics.json`
    in it gets ``"partial": true`` and the reason (its numbers are those of
    an unfinished command)."""
    directory = Path(directory)
    (directory / PARTIAL).write_text(f"a partial result: {why}\n", encoding="utf-8")
    metrics = directory / "metrics.json"
    if metrics.is_file():
        with contextlib.suppress(ValueError, OSError):
            data = json.loads(metrics.read_text(encoding="utf-8"))
            if isinstance(data, dict):
                write_json(metrics, {**data, "partial": True, "partial_reason": why})


def kept_words(where: Path, path: Path) -> str:
    """The words that say where a partial result of a command into `path` is."""
    where, path = Path(where), Path(path)
    return f"what was done is kept in {where}, marked partial ({PARTIAL})" + (
        f"; the finished output in {path} is kept as it was" if where != path else "")


def earlier_partial_note(path) -> str | None:
    """A note where the finished output `path` has beside it the partial
    result of an earlier interrupted command (`PATH.partial`, which a
    finished run leaves alone), else None."""
    beside = Path(path).with_name(Path(path).name + PARTIAL_SUFFIX)
    if not (beside / PARTIAL).is_file():
        return None
    return f"note: {beside} holds the partial result of an earlier interrupted run; remove it when done with it"


@contextlib.contextmanager
def partial_output(path, why: str) -> Iterator[tuple[Path, Path]]:
    """Write the partial result of an interrupted or stopped command into
    `path`, or beside it where `path` holds a finished output
    (`partial_directory`): a whole directory, as `output_directory` writes
    one, marked partial (`mark_partial`). Yields (the directory to write
    into, the directory it becomes)."""
    where = partial_directory(path)
    with output_directory(where) as tmp:
        yield tmp, where
        mark_partial(tmp, why)


@contextlib.contextmanager
def resumable_directory(path) -> Iterator[Path]:
    """Hold the lock of `path`, a directory a command fills in place and a
    rerun resumes (the calibration table: its finished rows are written as
    they come): an interrupt marks it partial (`mark_partial`), a run that
    finishes removes the mark; a failure or an interrupt before anything
    was written leaves no directory it created. Yields the directory
    (`lock_directory`)."""
    existed = os.path.lexists(path)
    with lock_directory(path) as path:
        try:
            yield path
        except BaseException as err:
            with contextlib.suppress(OSError):
                if not existed and not any(path.iterdir()):
                    path.rmdir()
                elif isinstance(err, KeyboardInterrupt):
                    mark_partial(path, str(err) or "interrupted")
                    err.kept = f"{path} marked partial ({PARTIAL}) until a run finishes it"
            raise
        with contextlib.suppress(FileNotFoundError):
            (path / PARTIAL).unlink()


def _keep_interrupted(err: BaseException, staging: Path, target: Path) -> None:
    """An interrupt inside `output_directory`: what the command had written
    into `staging` becomes the partial result (`partial_directory`), marked
    as such; the exception's text names it in place of the hidden staging
    directory, and its ``kept`` attribute says where it is. A lock held by
    another run on the partial directory, or a failure to write it,
    discards the staging directory as before."""
    where = partial_directory(target)
    why = str(err) or "interrupted"
    try:
        with _lock(where.parent, where.name, where):
            mark_partial(staging, why.replace(str(staging), str(where)))
            _publish(staging, where)
    except (OutputError, OSError):
        shutil.rmtree(staging, ignore_errors=True)
        return
    err.args = _renamed(err.args, staging, where)
    err.kept = kept_words(where, target)


def _renamed(args: tuple, staging: Path, where: Path) -> tuple:
    """An exception's `args` with the staging directory's name replaced by `where`."""
    return tuple(a.replace(str(staging), str(where)) if isinstance(a, str) else a for a in args)


# ------------------------------------------------------------- progress ---
#: The logger of the progress lines (`stage`): one line as each stage of
#: more than about 2 s begins (the model build, the equilibrium solve, the
#: FEM solve and fit, writing a VTU series), shown by the command line on
#: a terminal (`progress_to_stderr`).
PROGRESS = logging.getLogger("pbd_vs_fem.progress")

#: Set to 1 to show the progress lines where standard error is no terminal,
#: 0 to hide them on one.
PROGRESS_ENV = "PBD_VS_FEM_PROGRESS"


def stage(text: str) -> None:
    """Say that a stage of work begins, in words (``"building the model of
    astm_square"``): one progress line where they are shown."""
    PROGRESS.info(text)


def progress_wanted() -> bool:
    """Whether progress lines go to standard error: on a terminal, unless
    `PROGRESS_ENV` says otherwise."""
    forced = os.environ.get(PROGRESS_ENV, "").strip()
    if forced in ("0", "1"):
        return forced == "1"
    try:
        return sys.stderr is not None and sys.stderr.isatty()
    except (AttributeError, ValueError):  # no such method, or closed
        return False


class _Elapsed(logging.Formatter):
    """``[  12.3 s] text``, the seconds since the command began (the form
    of `compare`'s stage lines)."""

    def __init__(self):
        super().__init__()
        self.t0 = time.time()

    def format(self, record):
        return f"[{record.created - self.t0:6.1f} s] {record.getMessage()}"


@contextlib.contextmanager
def progress_to_stderr() -> Iterator[bool]:
    """Inside the block, `stage` lines go to standard error where
    `progress_wanted`; yields whether they do (a command passes it on, e.g.
    to the run's step bar)."""
    if not progress_wanted():
        yield False
        return
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(_Elapsed())
    level, propagate = PROGRESS.level, PROGRESS.propagate
    PROGRESS.addHandler(handler)
    PROGRESS.setLevel(logging.INFO)
    PROGRESS.propagate = False
    try:
        yield True
    finally:
        PROGRESS.removeHandler(handler)
        PROGRESS.setLevel(level)
        PROGRESS.propagate = propagate
