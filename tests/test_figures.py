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
