"""Writing output files so that none is ever left half-written.

Each file is written to a temporary name in its own directory and renamed
into place (`os.replace` is atomic on one file system): an interrupted run
leaves either the old file or the new one, never a torn one.
"""

from __future__ import annotations

import contextlib
import functools
import json
import os
import tempfile
from pathlib import Path
from typing import Iterator



@functools.lru_cache(maxsize=1)
def _file_mode() -> int:
    """The mode an ordinary open() gives a new file (mkstemp creates files
    readable by their owner only). The umask can only be read by setting
    it, so it is read once, when the first file is written."""
    umask = os.umask(0)
    os.umask(umask)
    return 0o666 & ~umask


@contextlib.contextmanager
def atomic_path(path, suffix: str | None = None) -> Iterator[Path]:
    """Yield a temporary path beside `path`; rename it to `path` on success.

    The temporary name keeps the file's suffix (some writers pick the format
    from it). On an exception the temporary file is removed and `path` is
    left as it was.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    suffix = path.suffix if suffix is None else suffix
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=".part" + suffix, dir=path.parent)
    os.close(fd)
    tmp = Path(tmp)
    try:
        yield tmp
        os.chmod(tmp, _file_mode())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        raise


def write_text(path, text: str) -> Path:
    """Write `text` to `path` atomically."""
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return Path(path)


def write_json(path, data) -> Path:
    """Write `data` as indented JSON to `path` atomically."""
    return write_text(path, json.dumps(data, indent=2, sort_keys=False) + "\n")


def save_figure(fig, path, **kw) -> Path:
    """Save a matplotlib figure to `path` atomically and close it."""
    import matplotlib.pyplot as plt

    with atomic_path(path) as tmp:
        fig.savefig(tmp, **kw)
    plt.close(fig)
    return Path(path)
