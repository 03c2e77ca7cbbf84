"""figures.save lays a figure out once for both files: the PNG must be the
one matplotlib's own tight-box savefig writes, pixel for pixel."""

import io

import numpy as np
import pytest

from pbd_vs_fem import figures


def _figure():
    fig, ax = figures.figure(figsize=(4, 3))
    sc = ax.scatter(np.arange(30.0), np.arange(30.0) ** 0.5, c=np.arange(30.0), s=4)
    figures.colorbar(fig, sc, ax, "a value (units)")
    figures.coordinate_labels(ax, "reference")
    ax.set_title("a title long enough to need the layout")
    figures.legend_outside(ax.plot([0, 29], [0, 5], label="a line")[0].axes)
    return fig


def _twin_log_figure():
    fig, ax = figures.figure(figsize=(5, 3))
    s = np.arange(1.0, 3000.0, 50.0)
    ax.plot(s, 1.0 / s, label="a decaying error")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax2 = ax.twinx()
    ax2.plot(s, np.minimum(s, 1000.0), color="0.6", label="a load (right axis)")
    ax2.set_ylabel("load (lattice units)")
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.16), ncol=2, frameon=False)
    ax.set_title("two y axes, log scales")
    return fig


def _shared_grid_figure():
    import matplotlib.pyplot as plt

    with plt.rc_context(figures.RC):
        fig, axes = plt.subplots(2, 2, figsize=(4, 3), sharex=True, sharey=True, layout="compressed", squeeze=False)
    rng = np.random.default_rng(0)
    for k, ax in enumerate(axes.flat):
        sc = ax.scatter(*rng.random((2, 50)), c=rng.random(50), s=3)
        ax.set_aspect("equal")
        ax.set_title(f"panel {k}")
    figures.colorbar(fig, sc, list(axes.flat), "a value (units)")
    fig.suptitle("a shared-axes grid")
    return fig


@pytest.mark.parametrize("make", [_twin_log_figure, _shared_grid_figure])  # _figure: the test below
def test_save_writes_the_png_matplotlib_would(tmp_path, make):
    """Twin and log axes (constrained layout), a shared grid (compressed)."""
    import matplotlib.pyplot as plt
    from PIL import Image

    ref = make()
    buf = io.BytesIO()
    dpi = 100  # the layout is the subject; fewer pixels to compare
    with plt.rc_context(figures.RC):
        ref.savefig(buf, dpi=dpi, format="png")
    plt.close(ref)
    png = figures.save(make(), tmp_path / "f.png", vector=False, dpi=dpi)
    assert np.array_equal(np.asarray(Image.open(buf)), np.asarray(Image.open(png)))


@pytest.mark.vector_figures
def test_save_writes_the_png_matplotlib_would_and_a_pdf(tmp_path):
    import matplotlib.pyplot as plt
    from PIL import Image

    ref = _figure()
    buf = io.BytesIO()
    with plt.rc_context(figures.RC):
        ref.savefig(buf, dpi=figures.DPI, format="png")  # savefig.bbox "tight", its own layout passes
    plt.close(ref)
    fig = _figure()
    png = figures.save(fig, tmp_path / "f.png")
    a = np.asarray(Image.open(buf))
    b = np.asarray(Image.open(png))
    assert a.shape == b.shape and np.array_equal(a, b)
    assert Image.open(png).info["dpi"] == pytest.approx((figures.DPI, figures.DPI), abs=0.01)
    pdf = png.with_suffix(".pdf").read_bytes()
    assert pdf.startswith(b"%PDF") and b"FontFile2" in pdf  # TrueType (pdf.fonttype 42) embedded
    assert not plt.fignum_exists(fig.number)  # closed


def test_save_of_a_figure_without_a_layout_engine(tmp_path):
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(2, 2))
    fig.add_subplot().plot([0, 1], [1, 0])
    png = figures.save(fig, tmp_path / "g.png", vector=False)
    assert png.exists() and not png.with_suffix(".pdf").exists()


def _embedded_fonts(pdf: bytes):
    """The TrueType fonts embedded in a PDF (its FontFile2 streams), parsed."""
    import re
    import zlib

    from fontTools.ttLib import TTFont

    fonts = []
    for ref in re.findall(rb"/FontFile2 (\d+) 0 R", pdf):
        m = re.search(rb"\n" + ref + rb" 0 obj\s*<<(.*?)>>\s*stream\r?\n", pdf, re.S)
        n = int(re.search(rb"/Length (\d+)", m.group(1)).group(1))
        data = pdf[m.end(): m.end() + n]
        fonts.append(TTFont(io.BytesIO(zlib.decompress(data) if b"FlateDecode" in m.group(1) else data)))
    return fonts


@pytest.mark.vector_figures
def test_pdf_embeds_one_subset_per_font(tmp_path):
    """ν and the minus sign (past U+00FF) share the subset of the Latin
    letters (ps.fonttype 42)."""
    fig = _figure()
    fig.axes[0].set_xlabel("ν − 1 (a Poisson ratio less one)")
    png = figures.save(fig, tmp_path / "f.png")
    fonts = _embedded_fonts(png.with_suffix(".pdf").read_bytes())
    assert len(fonts) == 1
    font = fonts[0]
    cmap = font.getBestCmap()
    assert {ord("ν"), ord("−"), ord("a"), ord("(")} <= set(cmap)
