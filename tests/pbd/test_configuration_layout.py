"""The configuration figure's layout on a flat body (ASTM-like bars): one
x scale for every panel, no blank band under the title or between the
panels, one colour bar for the figure."""

import numpy as np

from pbd_vs_fem.pbd import build_model, run
from pbd_vs_fem.pbd.plots import configuration_figure

from pbd_helpers import tensile


def test_flat_panels_share_x_and_sit_close_with_one_colour_bar():
    import matplotlib.pyplot as plt

    model = build_model(tensile(w=120.0, h=6.0, v=(2.0, 0.0), ramp=20, steps=40))
    traj = run(model, steps=40, every=10, progress=False)
    fig = configuration_figure(model, traj, [10, 20, 40], "pe1")
    try:
        fig.canvas.draw()
        r = fig.canvas.get_renderer()
        panels = [ax for ax in fig.axes if ax.get_label() != "<colorbar>"]
        bars = [ax for ax in fig.axes if ax.get_label() == "<colorbar>"]
        assert len(panels) == 3 and len(bars) == 1
        assert len({ax.get_xlim() for ax in panels}) == 1  # one x scale: the stretch reads across panels
        lo, hi = panels[-1].get_xlim()
        assert lo <= traj.positions[-1][:, 0].min() and traj.positions[-1][:, 0].max() <= hi
        boxes = [ax.get_tightbbox(r) for ax in panels]
        gaps = [(a.y0 - b.y1) / fig.dpi for a, b in zip(boxes, boxes[1:])]
        assert all(0.0 <= g < 0.35 for g in gaps), gaps
        title = fig._suptitle.get_window_extent(r)
        assert 0.0 <= (title.y0 - boxes[0].y1) / fig.dpi < 0.35  # no band under the title
        # the figure's height is its panels' (with their titles and ticks), its title's and its x label's
        labels = sum(t.get_window_extent(r).height for t in (fig._suptitle, fig._supxlabel)) / fig.dpi
        assert np.isclose(fig.get_figheight() - labels, sum(b.height for b in boxes) / fig.dpi, rtol=0.35)
    finally:
        plt.close(fig)


def test_grid_panels_share_one_scale_with_no_band_under_the_title():
    import matplotlib.pyplot as plt

    model = build_model(tensile(w=10.0, h=10.0, v=(0.2, 0.0), ramp=20, steps=40))
    traj = run(model, steps=40, every=10, progress=False)
    fig = configuration_figure(model, traj, [10, 20, 30, 40], "pe1")
    try:
        fig.canvas.draw()
        r = fig.canvas.get_renderer()
        panels = [ax for ax in fig.axes if ax.get_label() != "<colorbar>" and ax.axison]
        assert len(panels) == 4
        assert len({(ax.get_xlim(), ax.get_ylim()) for ax in panels}) == 1
        top = max(ax.get_tightbbox(r).y1 for ax in panels)
        assert 0.0 <= (fig._suptitle.get_window_extent(r).y0 - top) / fig.dpi < 0.35
        # panels with no drawn panel below them keep their x tick labels
        ncol = panels[0].get_subplotspec().get_gridspec().ncols
        for i, ax in enumerate(panels):
            labelled = any(t.get_visible() and t.get_text() for t in ax.get_xticklabels())
            assert labelled == (i + ncol >= 4), i
    finally:
        plt.close(fig)
