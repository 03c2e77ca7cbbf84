"""The configuration figure as a paper prints it: nothing drawn over
anything else (measured on the drawn boxes), one colour scale for all
panels, panels fitted to the body, no colours for a round-off field."""

import dataclasses

import numpy as np
import pytest

from pbd_vs_fem import figures
from pbd_vs_fem.catalogue import get_case
from pbd_vs_fem.pbd import build_model, run
from pbd_vs_fem.pbd.plots import colour_levels, configuration_figure, drawn_box, roundoff_bound

from pbd_helpers import tensile


def _is_bar(ax):
    return ax.get_label() == "<colorbar>"


def _ticks_in_view(axis, lo, hi):
    lo, hi = min(lo, hi), max(lo, hi)
    eps = 1e-9 * max(hi - lo, 1.0)
    return [t for t in axis.get_major_ticks() if lo - eps <= t.get_loc() <= hi + eps]


def _drawn_boxes(fig):
    """(owner, what, box) of every drawn axes, tick label, axis label,
    title and colour bar of `fig`, in pixels; the figure's own title and
    axis labels are owners of their own."""
    r = fig.canvas.get_renderer()
    out = []
    for k, ax in enumerate(fig.axes):
        if not ax.axison:
            continue
        owner = f"colour bar {k}" if _is_bar(ax) else f"panel {k}"
        out.append((owner, "axes", ax.get_window_extent(r)))
        for axis, (lo, hi) in ((ax.xaxis, ax.get_xlim()), (ax.yaxis, ax.get_ylim())):
            for t in _ticks_in_view(axis, lo, hi):
                for lab in (t.label1, t.label2):
                    if lab.get_visible() and lab.get_text():
                        out.append((owner, f"tick {lab.get_text()}", lab.get_window_extent(r)))
            if axis.label.get_visible() and axis.label.get_text():
                out.append((owner, "axis label", axis.label.get_window_extent(r)))
        if ax.title.get_text():
            out.append((owner, "title", ax.title.get_window_extent(r)))
    for name in ("_suptitle", "_supxlabel", "_supylabel"):
        text = getattr(fig, name, None)
        if text is not None and text.get_visible() and text.get_text():
            out.append((name, "text", text.get_window_extent(r)))
    return out


def _overlaps(a, b, tol=0.5):
    return a.x0 < b.x1 - tol and b.x0 < a.x1 - tol and a.y0 < b.y1 - tol and b.y0 < a.y1 - tol


def _assert_nothing_overlaps(fig):
    fig.canvas.draw()
    boxes = _drawn_boxes(fig)
    clashes = [(o1, w1, o2, w2) for i, (o1, w1, b1) in enumerate(boxes) for o2, w2, b2 in boxes[i + 1:]
               if o1 != o2 and _overlaps(b1, b2)]
    assert not clashes, clashes[:10]
    w, h = fig.canvas.get_width_height()
    outside = [(o, what) for o, what, b in boxes if b.x0 < -1 or b.y0 < -1 or b.x1 > w + 1 or b.y1 > h + 1]
    assert not outside, outside  # nothing cut off at the figure's edge
    return boxes


def _catalogue_run(name):
    model = build_model(get_case(name))
    return model, run(model, every=None, save_steps=True, progress=False)


@pytest.fixture(scope="module")
def oblique():
    return _catalogue_run("tensile_oblique_fracture")


@pytest.mark.parametrize("name, panels", [("tensile_oblique_fracture", 8), ("tensile_square_fracture", 6)])
def test_many_panels_draw_nothing_over_anything(name, panels, oblique):
    import matplotlib.pyplot as plt

    model, traj = oblique if name == "tensile_oblique_fracture" else _catalogue_run(name)
    assert len(model.case.saved_steps) == panels
    fig = configuration_figure(model, traj, model.case.saved_steps, model.case.figure_field)
    try:
        boxes = _assert_nothing_overlaps(fig)
        assert sum(what == "axes" and o.startswith("panel") for o, what, _ in boxes) == panels
        assert fig.get_figheight() <= figures.PAGE_HEIGHT  # the figure fits a page
    finally:
        plt.close(fig)


def test_the_overlap_check_sees_a_clash():
    """Two panels laid over each other are caught (the check can fail)."""
    import matplotlib.pyplot as plt

    fig, ax = figures.figure(figsize=(3, 2), layout=None)
    ax2 = fig.add_axes(ax.get_position().translated(0.1, 0.1))
    ax.set_title("a")
    ax2.set_title("b")
    try:
        with pytest.raises(AssertionError):
            _assert_nothing_overlaps(fig)
    finally:
        plt.close(fig)


def test_panels_share_one_colour_scale_with_one_colour_bar(oblique):
    import matplotlib.pyplot as plt

    model, traj = oblique
    steps = model.case.saved_steps
    fig = configuration_figure(model, traj, steps, "pe1")
    try:
        bars = [ax for ax in fig.axes if _is_bar(ax)]
        contours = [c for ax in fig.axes if not _is_bar(ax) for c in ax.collections if hasattr(c, "levels")]
        assert len(bars) == 1
        assert len(contours) == len(steps)
        assert len({tuple(c.levels) for c in contours}) == 1  # the same levels in every panel
        assert len({(c.norm.vmin, c.norm.vmax) for c in contours}) == 1
        # the scale covers the field of every panel, from the least to the greatest value drawn
        rows = [int(np.flatnonzero(traj.steps == t)[0]) for t in steps]
        body = traj.pe1[rows, : model.n_body]
        levels = contours[0].levels
        assert levels[0] <= body.min() and body.max() <= levels[-1]
        assert levels[-1] - levels[0] < 1.5 * np.ptp(body)
    finally:
        plt.close(fig)


def test_flat_panels_are_filled_by_the_body():
    """An ASTM bar (the catalogue's, run for its first figure steps): the
    y range is the body's own plus a marker's margin, the panel keeps equal
    aspect, and the figure's height leaves no band the panel does not use."""
    import matplotlib.pyplot as plt

    case = get_case("astm_square")
    steps = [s for s in case.saved_steps if s <= 160]
    model = build_model(case)
    traj = run(model, steps=max(steps), every=None, save_steps=steps, progress=False)
    fig = configuration_figure(model, traj, steps, "pe1")
    try:
        fig.canvas.draw()
        panels = [ax for ax in fig.axes if not _is_bar(ax) and ax.axison]
        assert len(panels) == len(steps)
        rows = [int(np.flatnonzero(traj.steps == t)[0]) for t in steps]
        y = traj.positions[rows][..., 1]
        bond = float(np.median(model.neighbours.length[model.neighbours.shell == 1]))
        w, h = fig.get_size_inches()
        for ax in panels:
            lo, hi = ax.get_ylim()
            assert lo <= y.min() and y.max() <= hi
            assert (hi - lo) - np.ptp(y) <= 1.2 * bond + 0.05 * np.ptp(y)  # no empty band in the panel
            box, cell = ax.get_position(), ax.get_position(original=True)
            assert np.isclose(box.height * h / (box.width * w), ax.get_data_ratio(), rtol=0.01)  # equal aspect
            assert (cell.height - box.height) * h <= 0.05  # the panel fills its row (inches)
        _assert_nothing_overlaps(fig)
    finally:
        plt.close(fig)


def test_a_round_off_field_gets_no_colours():
    """A field of 1e-27 (what an unloaded lattice's PE1 is in floating
    point) draws the body in the neutral colour, says so, and has no
    colour bar and no contour."""
    import matplotlib.pyplot as plt

    model = build_model(tensile(w=10.0, h=6.0, v=(0.5, 0.0), ramp=10, steps=20))
    traj = run(model, steps=20, every=10, progress=False)
    noise = 1e-27 * np.random.default_rng(0).random(traj.pe1.shape)
    fig = configuration_figure(model, dataclasses.replace(traj, pe1=noise), [10, 20], "pe1")
    try:
        _assert_nothing_overlaps(fig)
        assert not [ax for ax in fig.axes if _is_bar(ax)]
        panels = [ax for ax in fig.axes if ax.axison]
        assert len(panels) == 2
        for ax in panels:
            assert not [c for c in ax.collections if hasattr(c, "levels")]
            assert "uniform (round-off)" in ax.get_title()
            fills = [c for c in ax.collections if c.get_gid() != "sites"]
            assert len(fills) == 1
            assert np.allclose(fills[0].get_facecolor()[:, :3], 0.85)
    finally:
        plt.close(fig)
    # the same run's real field is contoured; a panel at rest among loaded ones keeps the figure's scale and
    # says that its one colour is round-off
    rest = traj.pe1.copy()
    rest[-1] = noise[-1]
    fig = configuration_figure(model, dataclasses.replace(traj, pe1=rest), [10, 20], "pe1")
    try:
        assert len([ax for ax in fig.axes if _is_bar(ax)]) == 1
        titles = [ax.get_title() for ax in fig.axes if ax.axison and not _is_bar(ax)]
        assert ["uniform (round-off)" in s for s in titles] == [False, True]
    finally:
        plt.close(fig)


def test_round_off_is_judged_against_the_field_and_the_pull():
    eps = np.finfo(float).eps
    assert roundoff_bound(np.zeros(3), pull=2.0, power=2) == pytest.approx(1e3 * eps * 4.0)
    assert roundoff_bound(np.zeros(3), pull=2.0, power=1) == pytest.approx(1e3 * eps * 2.0)
    assert roundoff_bound(np.array([0.0, 1e6]), pull=2.0) == pytest.approx(1e3 * eps * 1e6)
    assert colour_levels(np.array([0.0, 1e-27]), pull=1.0) is None
    assert colour_levels(1e6 + np.array([0.0, 1e-8]), pull=1.0) is None  # noise on a large value
    small = colour_levels(np.array([0.0, 1e-9]), pull=1.0)  # small, but far above round-off
    assert small is not None and small[0] <= 0.0 and small[-1] >= 1e-9


def test_drawn_box_holds_every_site_with_a_margin():
    model = build_model(tensile(w=10.0, h=6.0))
    x = np.stack([model.reference, model.reference + [5.0, 0.0]])
    lo, hi = drawn_box(model, x)
    assert np.all(lo < x.reshape(-1, 2).min(axis=0)) and np.all(hi > x.reshape(-1, 2).max(axis=0))
    assert np.all(x.reshape(-1, 2).min(axis=0) - lo <= 0.5 + 0.02 * np.ptp(x.reshape(-1, 2), axis=0) + 1e-12)


@pytest.mark.parametrize("n, aspect, cols", [(8, 6.0, 2), (6, 3.3, 2), (4, 20.0, 1), (4, 1.5, 2), (8, 1.0, 4),
                                             (1, 1.0, 1), (6, 1.0, 3)])
def test_panel_columns(n, aspect, cols):
    assert figures.panel_columns(n, aspect) == cols


@pytest.mark.parametrize("width", [0.9 * 4, 2.6, 1.0, 7.3])
def test_thumbnails_are_at_least_400_pixels_wide(tmp_path, width):
    import matplotlib.pyplot as plt
    from PIL import Image

    fig, ax = plt.subplots(figsize=(width, 0.95))
    ax.scatter([0, 1], [0, 1])
    path = figures.save_whole(fig, tmp_path / "t.png", dpi=figures.thumbnail_dpi(fig))
    with Image.open(path) as im:
        assert im.size[0] >= figures.THUMBNAIL_WIDTH
        assert im.size[0] <= max(figures.THUMBNAIL_WIDTH + width + 1, 72 * width + 1)  # within one dpi step
