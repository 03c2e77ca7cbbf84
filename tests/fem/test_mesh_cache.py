"""The on-disk mesh cache (`fem.mesh_cache`): a mesh read back is the one
made, keyed by all it depends on; anything else in its place (another
shape's mesh, a truncated file, a directory, a FIFO) is ignored, never
used and never waited on, and the mesh is made again."""

import os
import shutil
import threading

import numpy as np
import pytest

import pbd_vs_fem.fem.mesh as M
from pbd_vs_fem.fem import mesh_cache as MC
from pbd_vs_fem.fem.mesh import mesh_shape
from pbd_vs_fem.geometry import ASTMD638, Box, Rectangle

BOX = {"inner": Box(xmin=3.0, xmax=7.0, ymin=2.0, ymax=4.0)}


@pytest.fixture
def cache(tmp_path, monkeypatch):
    """A fresh cache directory, and no mesh memoised in the process."""
    monkeypatch.setenv(MC.CACHE_ENV, str(tmp_path))
    M._mesh_cached.cache_clear()
    yield tmp_path
    M._mesh_cached.cache_clear()


def _path(shape, h, regions, mesher="triangle"):
    key = MC.cache_key(shape, h, tuple(regions.items()), mesher)
    return MC.cache_path(MC.cache_dir(), key)


def _meshed_again(monkeypatch) -> list:
    """Count the meshings from here on (the real mesher still runs)."""
    calls = []
    real = M.triangulate
    monkeypatch.setattr(M, "triangulate", lambda *a, **k: calls.append(1) or real(*a, **k))
    M._mesh_cached.cache_clear()
    return calls


def _same(a, b) -> bool:
    return all(np.array_equal(getattr(a.mesh, k), getattr(b.mesh, k)) for k in ("p", "t", "facets", "t2f", "f2t"))


def test_a_cached_mesh_is_read_back_whole_and_not_made_again(cache, monkeypatch):
    s = Rectangle(10, 6)
    a = mesh_shape(s, 1.0, BOX)
    assert [f.name for f in cache.iterdir()] == [_path(s, 1.0, BOX).name]
    calls = _meshed_again(monkeypatch)
    b = mesh_shape(s, 1.0, BOX)
    assert not calls and _same(a, b)
    assert np.array_equal(a.mesh.subdomains["inner"], b.mesh.subdomains["inner"])
    assert (b.min_angle, b.deviation, b.method) == (a.min_angle, a.deviation, a.method)


def test_the_key_holds_the_shape_h_regions_mesher_and_format(monkeypatch):
    s, boxes = Rectangle(10, 6), tuple(BOX.items())
    k = MC.cache_key(s, 1.0, boxes, "triangle")
    assert len(k) == 64
    others = [MC.cache_key(Rectangle(10, 7), 1.0, boxes, "triangle"), MC.cache_key(s, 0.9, boxes, "triangle"),
              MC.cache_key(s, 1.0, (), "triangle"), MC.cache_key(s, 1.0, boxes, "triangle-refine")]
    monkeypatch.setattr(MC, "MESH_FORMAT", MC.MESH_FORMAT + 1)
    others.append(MC.cache_key(s, 1.0, boxes, "triangle"))
    assert len({k, *others}) == 6


def test_another_shapes_mesh_copied_over_the_file_is_not_used(cache, monkeypatch):
    right, other = Rectangle(10, 6), Rectangle(12, 6)
    good = mesh_shape(right, 1.0, BOX)
    mesh_shape(other, 1.0, BOX)
    shutil.copyfile(_path(other, 1.0, BOX), _path(right, 1.0, BOX))
    calls = _meshed_again(monkeypatch)
    back = mesh_shape(right, 1.0, BOX)
    assert calls and _same(back, good)
    # and the file now holds the right mesh again
    hit = MC.load(_path(right, 1.0, BOX), MC.cache_key(right, 1.0, tuple(BOX.items()), "triangle"), right, BOX)
    assert hit is not None and np.array_equal(hit.t, good.mesh.t)


def test_a_file_with_the_right_key_but_another_mesh_fails_the_area_check(cache):
    right, other = Rectangle(10, 6), Rectangle(12, 6)
    a, b = mesh_shape(right, 1.0, {}), mesh_shape(other, 1.0, {})
    key = MC.cache_key(right, 1.0, (), "triangle")
    path = _path(right, 1.0, {})
    MC.store(path, key, b.mesh, {}, b.deviation, b.min_angle, b.method)  # forged: right's key, other's mesh
    assert MC.load(path, key, right, {}) is None
    MC.store(path, key, a.mesh, {}, a.deviation, a.min_angle, a.method)
    assert MC.load(path, key, right, {}) is not None


def test_a_truncated_file_is_meshed_again_and_replaced(cache, monkeypatch):
    s = Rectangle(10, 6)
    a = mesh_shape(s, 1.0, BOX)
    path = _path(s, 1.0, BOX)
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    calls = _meshed_again(monkeypatch)
    assert _same(mesh_shape(s, 1.0, BOX), a) and calls
    assert MC.load(path, MC.cache_key(s, 1.0, tuple(BOX.items()), "triangle"), s, BOX) is not None


def test_a_directory_in_the_files_place_is_ignored_and_left(cache, monkeypatch):
    s = Rectangle(10, 6)
    path = _path(s, 1.0, BOX)
    path.mkdir(parents=True)
    calls = _meshed_again(monkeypatch)
    sm = mesh_shape(s, 1.0, BOX)
    assert calls and sm.mesh.nvertices > 0
    assert path.is_dir() and not list(cache.glob("*.tmp"))


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="no FIFOs here")
def test_a_fifo_in_the_files_place_is_never_opened_nor_waited_on(cache, monkeypatch):
    s = Rectangle(10, 6)
    path = _path(s, 1.0, BOX)
    path.parent.mkdir(parents=True, exist_ok=True)
    os.mkfifo(path)
    calls = _meshed_again(monkeypatch)
    out = []
    worker = threading.Thread(target=lambda: out.append(mesh_shape(s, 1.0, BOX)), daemon=True)
    worker.start()
    worker.join(120)
    if worker.is_alive():  # blocked on the FIFO: free it so the suite goes on
        with open(path, "wb"):
            pass
        worker.join(10)
        pytest.fail("meshing waited on a FIFO in the cache")
    assert calls and out and out[0].mesh.nvertices > 0
    assert path.is_file()  # the FIFO was replaced by the mesh


@pytest.mark.skipif(not os.path.exists("/dev/zero"), reason="no /dev/zero here")
def test_a_link_to_a_device_in_the_files_place_is_never_read(cache, monkeypatch):
    """/dev/zero would read forever: the link's target is not a regular file."""
    s = Rectangle(10, 6)
    path = _path(s, 1.0, BOX)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.symlink_to("/dev/zero")
    assert MC.load(path, MC.cache_key(s, 1.0, tuple(BOX.items()), "triangle"), s, BOX) is None
    calls = _meshed_again(monkeypatch)
    assert mesh_shape(s, 1.0, BOX).mesh.nvertices > 0 and calls


def test_concurrent_writers_leave_one_whole_file(cache):
    s = Rectangle(30, 10)
    out = []
    threads = [threading.Thread(target=lambda: out.append(M._build(s, 0.5, (), "triangle"))) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    files = list(cache.glob("*.npz"))
    assert len(files) == 1 and not list(cache.glob("*.tmp"))
    back = MC.load(files[0], MC.cache_key(s, 0.5, (), "triangle"), s, {})
    assert back is not None and all(np.array_equal(back.t, o.mesh.t) for o in out)


def test_an_arc_shape_passes_its_own_area_check(cache):
    s = ASTMD638("IV")
    a = mesh_shape(s, 2.0, {})
    hit = MC.load(_path(s, 2.0, {}), MC.cache_key(s, 2.0, (), "triangle"), s, {})
    assert hit is not None and np.array_equal(hit.t, a.mesh.t)


def test_cache_dir_follows_the_environment(monkeypatch, tmp_path):
    monkeypatch.setenv(MC.CACHE_ENV, "off")
    assert MC.cache_dir() is None
    monkeypatch.delenv(MC.CACHE_ENV)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert MC.cache_dir() == tmp_path / "pbd-vs-fem" / "meshes"
