import os

# Tests mesh afresh: a mesh read back from the user's on-disk cache could
# hide a change of the mesher (the cache's own tests point it at tmp_path).
os.environ["PBD_VS_FEM_CACHE"] = "off"

import pytest


@pytest.fixture(autouse=True)
def _figures_as_png_only(request):
    """Figures written in-process come as PNG only (`figures.raster_only`):
    the PDF copies double the figure time and only the tests marked
    `vector_figures` look at them (tests/test_figures.py, the FEM, run and
    compare outputs), so those write them."""
    if request.node.get_closest_marker("vector_figures"):
        yield
        return
    from pbd_vs_fem.figures import raster_only

    with raster_only():
        yield
