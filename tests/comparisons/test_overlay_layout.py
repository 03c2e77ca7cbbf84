"""The overlay figure's layout: no blank band between its panels on a
flat body (ASTM-like), one panel where a close-up would show the whole body."""

import pytest

from pbd_vs_fem.comparisons.outputs.figure_data import overlay_data
from pbd_vs_fem.comparisons.outputs.plots import draw_overlay
from pbd_vs_fem.comparisons.studies.compare import compare_case


def _gaps(fig):
    """Inches between consecutive panels' drawn extents (labels and titles included), top to bottom."""
    fig.canvas.draw()
    r = fig.canvas.get_renderer()
    boxes = [ax.get_tightbbox(r) for ax in fig.axes]
    return [(a.y0 - b.y1) / fig.dpi for a, b in zip(boxes, boxes[1:])]


@pytest.mark.parametrize("width, height, panels", [(120.0, 6.0, 2), (16.0, 16.0, 1)])
def test_overlay_panels_sit_close_and_a_compact_body_gets_one_panel(strip_case, width, height, panels):
    import matplotlib.pyplot as plt

    comp = compare_case(strip_case(width=width, height=height, d=0.5, h=2.0), lag=False)
    fig = draw_overlay(overlay_data(comp))
    try:
        assert len(fig.axes) == panels
        for gap in _gaps(fig):
            assert 0.0 <= gap < 0.35, gap  # no overlap, no wide blank band
        # the whole-body panel is as tall as its equal-aspect data needs (no blank band inside it)
        a1 = fig.axes[0]
        box = a1.get_position()
        w_in, h_in = box.width * fig.get_figwidth(), box.height * fig.get_figheight()
        x0, x1 = a1.get_xlim()
        y0, y1 = a1.get_ylim()
        assert h_in / w_in == pytest.approx((y1 - y0) / (x1 - x0), rel=0.02)
        # and the figure holds little more than its panels: its height is not padded out
        heights = sum(ax.get_tightbbox(fig.canvas.get_renderer()).height / fig.dpi for ax in fig.axes)
        assert fig.get_figheight() < heights + 0.35 * len(fig.axes) + 0.4
    finally:
        plt.close(fig)


def test_the_close_up_draws_the_triangles_it_shows_and_looks_as_with_the_whole_mesh(strip_case):
    """The close-up panel draws the mesh's triangles that meet its window,
    not all of them clipped: the pixels are the same as with the whole
    mesh, and a window the deformed mesh misses draws no mesh at all."""
    import io

    import matplotlib.pyplot as plt
    import matplotlib.tri as mtri
    import numpy as np

    from pbd_vs_fem.comparisons.outputs import figure_data, plots

    comp = compare_case(strip_case(width=120.0, height=6.0, d=0.5, h=2.0), lag=False)
    d = figure_data.overlay_data(comp)
    tri = mtri.Triangulation(d["mesh_x"], d["mesh_y"], d["triangles"])
    w = d["window"]
    away = (w[0] + 1e4, w[1] + 1e4, w[2], w[3])

    def pixels(window, whole):
        fig, ax = plt.subplots(figsize=(4, 2), dpi=100)
        plots._overlay_axes(ax, d, tri, window, whole_mesh=whole)
        buf = io.BytesIO()
        fig.savefig(buf, format="rgba", dpi=100)
        plt.close(fig)
        return buf.getvalue(), len(ax.lines), ax

    sub, n_sub, ax_sub = pixels(w, False)
    whole, n_whole, _ = pixels(w, True)
    assert sub == whole and n_sub == n_whole
    drawn = ax_sub.lines[0].get_xydata()
    assert 0 < np.isfinite(drawn[:, 0]).sum() < 0.5 * 3 * 2 * len(d["triangles"])  # a part of the mesh's edges
    _, n_away, _ = pixels(away, False)
    assert n_away == 0
