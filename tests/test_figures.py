"""The house style's files (pbd_vs_fem/figures.py): a PNG at DPI and a PDF
beside it, dense point clouds embedded in the PDF as an image, and the
quick previews' PNG-only mode."""

import re

import numpy as np
import pytest
from PIL import Image

from pbd_vs_fem import figures

pytestmark = pytest.mark.vector_figures


def _scatter(n):
    fig, ax = figures.figure(figsize=(3, 2))
    rng = np.random.default_rng(0)
    ax.scatter(*rng.random((2, n)), s=2)
    ax.plot([0, 1], [0, 1], label="a line")
    figures.coordinate_labels(ax)
    return fig


def _images(pdf):
    return len(re.findall(rb"/Subtype\s*/Image", pdf.read_bytes()))


def test_dense_artists_are_an_image_in_the_pdf_and_the_rest_stays_vector(tmp_path):
    sparse = figures.save(_scatter(50), tmp_path / "sparse.png")
    dense = figures.save(_scatter(figures.RASTER_ABOVE + 1), tmp_path / "dense.png")
    assert _images(sparse.with_suffix(".pdf")) == 0
    assert _images(dense.with_suffix(".pdf")) >= 1  # the image (and its alpha mask)
    text = dense.with_suffix(".pdf").read_bytes()
    assert b"/Font" in text  # the labels are still text
    with Image.open(dense) as im:
        assert round(im.info["dpi"][0]) == figures.DPI


def test_raster_only_writes_the_png_alone(tmp_path):
    with figures.raster_only():
        png = figures.save(_scatter(10), tmp_path / "a.png")
        assert figures.saved_files(png) == [png]
    assert png.is_file() and not png.with_suffix(".pdf").exists()
    png = figures.save(_scatter(10), tmp_path / "b.png")  # the block is over
    assert figures.saved_files(png) == [png, png.with_suffix(".pdf")] and png.with_suffix(".pdf").is_file()


@pytest.mark.parametrize("lims", [(1e-3, 1e5), (0.15, 0.9), (2e-7, 3e-6), (1.0, 2.7e3)])
def test_log_axis_labels_are_matplotlibs_written_as_plain_text(lims):
    import matplotlib.pyplot as plt

    def plain(s):  # the mathtext label, rewritten by hand
        m = re.fullmatch(r"\$\\mathdefault\{(?:([0-9.]+)\\times)?10\^\{(-?\d+)\}\}\$", s)
        if m is None:
            return s
        sup = dict(zip("-0123456789", "⁻⁰¹²³⁴⁵⁶⁷⁸⁹"))
        return (m.group(1) + "×" if m.group(1) else "") + "10" + "".join(sup[c] for c in m.group(2))

    fig, ax = plt.subplots()
    ax.set_yscale("log")
    ax.set_ylim(*lims)
    fig.canvas.draw()
    ref = [[t.get_text() for t in ax.get_yticklabels(minor=m)] for m in (False, True)]
    figures.plain_log_labels(fig)
    fig.canvas.draw()
    got = [[t.get_text() for t in ax.get_yticklabels(minor=m)] for m in (False, True)]
    plt.close(fig)
    assert any(r.startswith("$") for r in ref[0] + ref[1])  # matplotlib writes mathtext here
    assert got == [[plain(r) for r in rr] for rr in ref]
    assert not any("$" in g for g in got[0] + got[1])


def test_a_saved_log_figure_has_no_mathtext_labels(tmp_path):
    fig, ax = figures.figure()
    ax.loglog([1, 10, 100], [1e-3, 1e-2, 1e-1])
    figures.save(fig, tmp_path / "log.png")
    labels = [t.get_text() for t in ax.get_xticklabels() + ax.get_yticklabels()]
    assert "10⁻²" in labels and "10¹" in labels and not any("$" in s for s in labels)
    assert (tmp_path / "log.pdf").stat().st_size > 0
