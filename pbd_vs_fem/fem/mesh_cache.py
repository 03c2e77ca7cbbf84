"""The on-disk mesh cache: a mesh is stored under the hash of everything
that determines it and checked against it when read back.

The key (`cache_key`) hashes the format version `MESH_FORMAT`, the
mesher and every setting of it (Triangle's bounds and version, the
placement's parameters), the shape, h and the boxes. The file holds the
whole key and the mesh; `load` uses a file only when it is a regular
file (checked before it is opened, and again on the open descriptor: a
FIFO in its place would block an open for reading), it reads whole, its
key is the one asked for, its region names are the ones asked for, its
arrays have consistent shapes and in-range indices, and its triangles
cover the shape's area (to the boundary's deviation from the true arcs)
inside the shape's bounds. Anything else (another shape's mesh copied
over the file, a truncated or foreign file, a directory, a FIFO, a
device) is ignored and the mesh is made again; `store` then writes a
temporary beside it and renames it over a file or a FIFO (a directory in
the way stays, and the next run meshes again).
"""

from __future__ import annotations

import hashlib
import io
import math
import os
import stat
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import triangle

from . import meshers, placement
from .pslg import segment_length

#: Environment variable naming the on-disk mesh cache directory; "off"
#: (or "0", "none", "") disables the cache.
CACHE_ENV = "PBD_VS_FEM_CACHE"
#: Part of every cache key: bump it when the meshes a version makes, or the
#: file's layout, change (5: the key stored in the file and checked).
MESH_FORMAT = 5


@dataclass(frozen=True, eq=False)
class CachedMesh:
    """What a cache file holds: vertices p (2, N), triangles t (3, M), the
    facet arrays (facets, t2f, f2t) and the mesh's measures."""

    p: np.ndarray
    t: np.ndarray
    facets: tuple[np.ndarray, np.ndarray, np.ndarray]
    deviation: float
    min_angle: float
    method: str


def cache_dir() -> Path | None:
    """Where meshes are cached on disk, or None when the cache is off.

    ``$PBD_VS_FEM_CACHE`` if set ("off", "0", "none" or empty: no cache),
    else ``$XDG_CACHE_HOME/pbd-vs-fem/meshes`` (``~/.cache`` without XDG).
    """
    v = os.environ.get(CACHE_ENV)
    if v is not None:
        if v.strip().lower() in ("", "0", "off", "none", "false"):
            return None
        return Path(v).expanduser()
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "pbd-vs-fem" / "meshes"


def cache_key(shape, h: float, boxes, mesher: str) -> str:
    """The hash (64 hex digits) of everything a mesh depends on; its file
    is named by the first 32."""
    text = repr((MESH_FORMAT, mesher, meshers.MIN_ANGLE, meshers.AREA_FACTOR, getattr(triangle, "__version__", ""),
                 meshers.PLACED_MIN_ANGLE, meshers.PLACED_RADIUS_RATIO, meshers.PLACED_GOOD_ANGLE,
                 meshers.PLACED_GOOD_RATIO, meshers.QUALITY_ROUNDS, placement.ALGORITHM, shape, float(h),
                 tuple(boxes)))
    return hashlib.sha256(text.encode()).hexdigest()


def cache_path(directory: Path, key: str) -> Path:
    """The file of `key` in `directory`."""
    return directory / f"{key[:32]}.npz"


def _read_regular(path: Path) -> bytes | None:
    """The bytes of `path` if it is a regular file, else None, never
    blocking: the type is checked before the open (a FIFO's open would
    wait for a writer) and on the descriptor after it (in case the file
    was swapped in between)."""
    try:
        if not stat.S_ISREG(os.stat(path).st_mode):
            return None
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK)
    except OSError:
        return None
    try:
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            return None
        with os.fdopen(fd, "rb", closefd=False) as f:
            return f.read()
    except OSError:
        return None
    finally:
        os.close(fd)


def _arrays(data: bytes, key: str, names: list[str]) -> CachedMesh | None:
    """The mesh in `data` where its key and region names are the ones asked
    for and its arrays fit together; None otherwise."""
    try:
        with np.load(io.BytesIO(data), allow_pickle=False) as z:
            if str(z["key"]) != key or [str(n) for n in z["names"]] != names:
                return None
            p, t, facets, t2f, f2t = (np.asarray(z[k]) for k in ("p", "t", "facets", "t2f", "f2t"))
            deviation, angle, method = float(z["deviation"]), float(z["min_angle"]), str(z["method"])
    except Exception:  # truncated, foreign, missing fields: not this mesh
        return None
    n, m = p.shape[1] if p.ndim == 2 else 0, t.shape[1] if t.ndim == 2 else 0
    nf = facets.shape[1] if facets.ndim == 2 else 0
    fits = (p.shape == (2, n) and n >= 3 and p.dtype.kind == "f" and np.isfinite(p).all()
            and t.shape == (3, m) and m >= 1 and t.dtype.kind in "iu" and t.min() >= 0 and t.max() < n
            and facets.shape == (2, nf) and facets.dtype.kind in "iu" and facets.min() >= 0 and facets.max() < n
            and t2f.shape == (3, m) and t2f.dtype.kind in "iu" and t2f.min() >= 0 and t2f.max() < nf
            and f2t.shape == (2, nf) and f2t.dtype.kind in "iu" and f2t.max() < m and f2t.min() >= -1
            and math.isfinite(deviation) and deviation >= 0)
    if not fits:
        return None
    return CachedMesh(p, t, (facets, t2f, f2t), deviation, angle, method)


def _covers(shape, c: CachedMesh) -> bool:
    """Whether the triangles lie in the shape's bounds, are counter-clockwise
    and cover its area (to the chords' deviation from the arcs)."""
    x0, y0, x1, y1 = shape.bounds
    size = max(x1 - x0, y1 - y0)
    tol = c.deviation + 1e-9 * size
    p, t = c.p, c.t
    if p[0].min() < x0 - tol or p[0].max() > x1 + tol or p[1].min() < y0 - tol or p[1].max() > y1 + tol:
        return False
    a, b, d = p[:, t[0]], p[:, t[1]], p[:, t[2]]
    cross = (b[0] - a[0]) * (d[1] - a[1]) - (b[1] - a[1]) * (d[0] - a[0])
    if not (cross > 0).all():
        return False
    # the chords differ from the arcs by at most deviation x their length
    perimeter = sum(segment_length(s) for s in shape.boundary())
    return abs(0.5 * float(cross.sum()) - float(shape.area)) <= c.deviation * perimeter + 1e-9 * float(shape.area)


def load(path: Path, key: str, shape, regions) -> CachedMesh | None:
    """The mesh cached in `path` if it is the one of `key` (the shape
    `shape`, tagged with `regions`' names) and whole; None otherwise
    (missing, not a regular file, truncated, another mesh)."""
    data = _read_regular(path)
    if data is None:
        return None
    c = _arrays(data, key, list(regions))
    if c is None or not _covers(shape, c):
        return None
    return c


def store(path: Path, key: str, mesh, regions, deviation: float, angle: float, method: str) -> None:
    """Write atomically: a temporary in the same directory, then rename over.
    A cache that cannot be written (read-only, full, a directory in the
    way) only costs the next run a re-mesh."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.stem, suffix=".tmp")
        try:
            with os.fdopen(fd, "wb") as f:
                np.savez(f, key=np.array(key), p=mesh.p, t=mesh.t, facets=mesh.facets, t2f=mesh.t2f, f2t=mesh.f2t,
                         names=np.array(list(regions), dtype=str), deviation=deviation, min_angle=angle,
                         method=np.array(method))
            os.replace(tmp, path)
        except BaseException:
            os.unlink(tmp)
            raise
    except OSError:
        pass
