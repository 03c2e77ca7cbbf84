"""The overlay figure's layout: no blank band between its panels on a
flat body (ASTM-like), one panel where a close-up would show the whole body."""

import pytest

from pbd_vs_fem.comparisons.compare import compare_case
from pbd_vs_fem.comparisons.plots import overlay_figure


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
    fig = overlay_figure(comp)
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
