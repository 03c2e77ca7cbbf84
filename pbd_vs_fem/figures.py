"""The house style of every figure: one place for sizes, labels and files.

Every figure module (pbd/plots.py, fem/plots.py, comparisons/plots.py, the
report's figures) uses these few functions:

- `figure(...)`: `plt.subplots` under the house style (fonts, line widths);
- `coordinate_labels(ax, "reference" | "deformed")`: axis labels with units,
  saying which configuration the coordinates belong to;
- `colorbar(fig, mappable, ax, label)`: a colour bar that always says what
  it measures;
- `legend_outside(ax)`: the legend beside the axes, never over the data;
- `save(fig, path)`: PNG at `DPI` (>= 200) plus a vector PDF beside it,
  each written atomically; the figure is closed (`raster_only()`: the PNG
  alone, for previews such as the quick report); `save_whole(fig, path)`:
  one file as drawn (thumbnails);
- `headless()`: matplotlib itself, for the few calls the functions above
  do not cover (a triangulation, a tick locator): the one place the
  package imports it.

Lengths are in lattice units (the lattice spacing a = 1 unless a case says
otherwise); displacements and errors are divided by d, the largest leader
displacement, where the label says "/ d".
"""

from __future__ import annotations

import contextlib
import contextvars
from pathlib import Path

import numpy as np

from .io import atomic_path


def headless():
    """matplotlib, with the parts the package draws with loaded (`pyplot`,
    `tri`, `ticker`, `collections`), drawing off screen unless the caller
    chose a backend already (importing the figure code leaves the backend
    alone; drawing picks Agg). Every module of the package asks here for
    matplotlib rather than importing it: a process that draws nothing
    never loads it."""
    import matplotlib  # lazy: matplotlib's import (0.3 s of CPU with pyplot) only where a figure is drawn

    matplotlib.use("Agg", force=False)
    import matplotlib.collections, matplotlib.pyplot, matplotlib.ticker, matplotlib.tri  # lazy: as matplotlib's, above
    return matplotlib

#: Resolution of every PNG.
DPI = 200
#: The formats written for each figure: the PNG (reports, screens) and a
#: vector copy for a paper.
VECTOR = "pdf"
#: Length unit of every coordinate axis.
UNIT = "lattice units"

RC = {
    "font.size": 9,
    "axes.titlesize": 9,
    "axes.labelsize": 9,
    "legend.fontsize": 8,
    "xtick.labelsize": 8,
    "ytick.labelsize": 8,
    "figure.titlesize": 10,
    "lines.linewidth": 1.2,
    "savefig.bbox": "tight",
    "savefig.pad_inches": 0.05,
    "pdf.fonttype": 42,  # TrueType in PDFs: editable text in a paper's figure
    # matplotlib's PDF backend sizes its font subsets by ps.fonttype: at the
    # default (3) every character past U+00FF (ν, the minus sign) opens a
    # second subset of the same font, and each subset costs one fontTools
    # pass over the whole font file. At 42: one subset per font and PDF.
    # (No PostScript is written.)
    "ps.fonttype": 42,
}


@contextlib.contextmanager
def style():
    """The house rcParams, for code that builds figures by hand."""
    with headless().pyplot.rc_context(RC):
        yield


def figure(nrows: int = 1, ncols: int = 1, **kw):
    """`plt.subplots` in the house style (constrained layout unless asked)."""
    plt = headless().pyplot
    kw.setdefault("layout", "constrained")
    with plt.rc_context(RC):
        return plt.subplots(nrows, ncols, **kw)


#: A body wider than this times its height is drawn in flat panels, whose
#: y axis gets the short label.
WIDE = 3.0


def is_wide(points) -> bool:
    """Whether a body (its points, (N, 2)) is drawn in flat panels."""
    ext = np.ptp(np.asarray(points, dtype=float), axis=0)
    return bool(ext[0] > WIDE * max(ext[1], 1e-12))


#: Width (inches) of a paper's text block: a figure of panels fills it.
PAGE_WIDTH = 7.0
#: Height (inches) of a paper's text block: a figure taller than this does
#: not fit a page.
PAGE_HEIGHT = 9.0
#: The lowest (inches) a panel of a grid should be: below it tick labels
#: crowd the axis, so fewer panels share a row ...
MIN_PANEL_HEIGHT = 1.0
#: ... unless stacking them runs past `PAGE_HEIGHT`; then panels down to
#: this height are accepted.
LOW_PANEL_HEIGHT = 0.45
#: The most panels side by side.
MAX_COLUMNS = 4
#: What a row of panels needs beside its axes (inches): y tick labels and
#: label on the left, the colour bar and its label on the right; and what
#: it needs above and below (the panel's title, the gap to the next row).
_ROW_MARGIN = 1.6
_ROW_GAP = 0.35


def _panel_height(n_cols: int, aspect: float, width: float) -> float:
    return (width - _ROW_MARGIN) / n_cols / max(aspect, 1e-12)


def panel_columns(n: int, aspect: float) -> int:
    """How many of `n` panels, each `aspect` (width / height) wide, share a
    row of a figure `PAGE_WIDTH` inches wide: of the counts whose panels are at
    least `MIN_PANEL_HEIGHT` high and whose figure fits `PAGE_HEIGHT`, the
    one leaving the fewest empty cells, then the most columns; failing that
    the fewest columns that fit the page with panels at least
    `LOW_PANEL_HEIGHT` high; 1 where none does (long bars stack)."""
    counts = range(1, min(n, MAX_COLUMNS) + 1)

    def height(c):
        return -(-n // c) * (_panel_height(c, aspect, PAGE_WIDTH) + _ROW_GAP) + 0.6

    fits = [c for c in counts if _panel_height(c, aspect, PAGE_WIDTH) >= MIN_PANEL_HEIGHT and height(c) <= PAGE_HEIGHT]
    if fits:
        return min(fits, key=lambda c: (-(-n // c) * c - n, -c))
    low = [c for c in counts if _panel_height(c, aspect, PAGE_WIDTH) >= LOW_PANEL_HEIGHT and height(c) <= PAGE_HEIGHT]
    return min(low) if low else 1


def panel_grid(n: int, span, colour_bar: bool = True):
    """A figure `PAGE_WIDTH` inches wide with a grid of `n` panels, each to show
    `span` (dx, dy) at equal aspect; its height follows from the panels'
    aspect (`fit_panels` makes it exact once the panels are drawn). The
    caller gives every panel the same limits: one x and one y scale. (The
    axes are not shared: matplotlib then measures each axis's tick labels
    against every sibling's at each layout, an eight-panel figure's layout
    cost three times over, measured.) Returns (fig, axes (rows, cols))."""
    dx, dy = (max(float(v), 1e-12) for v in span)
    ncol = panel_columns(n, dx / dy)
    nrow = -(-n // ncol)
    panel = _panel_height(ncol, dx / dy, PAGE_WIDTH + (0.0 if colour_bar else 0.6))
    return figure(nrow, ncol, figsize=(PAGE_WIDTH, nrow * (panel + _ROW_GAP) + 0.6), squeeze=False)


def panel_labels_outer(axes, n: int) -> None:
    """Label only the outer sides of a grid of `n` drawn panels (the rest of
    `axes` switched off): x tick labels under the lowest drawn panel of each
    column, y tick labels beside the first column, and the panels' axis
    labels once for the figure (they share their scales, so inner labels
    would only repeat them, and a long y label beside a low panel would
    run into the panels above and below)."""
    nrow, ncol = axes.shape
    first = axes.ravel()[0]
    xlabel, ylabel = first.get_xlabel(), first.get_ylabel()
    for i, ax in enumerate(axes.ravel()):
        if i >= n:
            ax.axis("off")
            continue
        ax.xaxis.set_tick_params(labelbottom=i + ncol >= n)
        ax.yaxis.set_tick_params(labelleft=i % ncol == 0)
        ax.set_xlabel("")
        ax.set_ylabel("")
    size = first.xaxis.label.get_fontsize()
    fig = first.figure
    if xlabel:
        fig.supxlabel(xlabel, fontsize=size)
    if ylabel:
        fig.supylabel(ylabel, fontsize=size)


def fit_panels(fig, panels) -> None:
    """Set the height of `fig` (its width kept) so that its equal-aspect
    `panels` fill their layout cells: no band above or below a panel that
    its aspect leaves empty.

    The layout engine's result depends a little on the layout it starts
    from (the colour bar's and the tick labels' boxes of the last pass), so
    it runs once before the first measurement and once after the last
    change; in between, each round takes up the slack the last one left
    (two rounds: within 0.05 in, measured on the catalogue's figures)."""
    engine = fig.get_layout_engine()
    if engine is None:
        return
    engine.execute(fig)
    for _ in range(2):
        engine.execute(fig)
        w, h = fig.get_size_inches()
        slack = {}
        for ax in panels:
            cell = ax.get_position(original=True)
            spare = cell.height * h - cell.width * w * ax.get_data_ratio()
            row = ax.get_subplotspec().rowspan.start
            slack[row] = min(slack.get(row, spare), spare)
        fig.set_figheight(max(h - sum(slack.values()), 0.5))
    engine.execute(fig)


#: The least width (pixels) of a thumbnail (the reproduction matrix's
#: images): enough to tell a crack or a neck from the lattice around it.
THUMBNAIL_WIDTH = 400


def thumbnail_dpi(fig) -> int:
    """The resolution (72 at least) at which `fig`, saved whole (no tight
    box), is at least `THUMBNAIL_WIDTH` pixels wide."""
    return max(72, int(-(-(THUMBNAIL_WIDTH + 0.5) // fig.get_figwidth())))


def coordinate_labels(ax, configuration: str = "reference", compact: bool = False) -> None:
    """Label x and y as coordinates of the reference or deformed configuration.

    `compact` (flat panels of a long specimen, too low for a long y label)
    puts both names and the unit under the x axis and leaves "y" beside.
    """
    if configuration not in ("reference", "deformed"):
        raise ValueError(f"configuration must be 'reference' or 'deformed', got {configuration!r}")
    if compact:
        ax.set_xlabel(f"{configuration} x; y likewise ({UNIT})")
        ax.set_ylabel("y")
    else:
        ax.set_xlabel(f"{configuration} x ({UNIT})")
        ax.set_ylabel(f"{configuration} y ({UNIT})")


def colorbar(fig, mappable, ax, label: str, **kw):
    """A colour bar with its label (what the colour measures, with units)."""
    kw.setdefault("shrink", 0.85)
    if kw.get("location") in ("bottom", "top"):
        kw.setdefault("aspect", 40)
    cb = fig.colorbar(mappable, ax=ax, **kw)
    cb.set_label(label)
    if kw.get("location") in ("bottom", "top"):
        cb.ax.locator_params(nbins=6)  # tick labels side by side must not run together
    return cb


def legend_outside(ax, where: str = "right", **kw):
    """The legend beside the axes (right) or below them, never over the data."""
    if where == "right":
        kw.setdefault("loc", "upper left")
        kw.setdefault("bbox_to_anchor", (1.02, 1.0))
    elif where == "below":
        kw.setdefault("loc", "upper center")
        kw.setdefault("bbox_to_anchor", (0.5, -0.18))
        kw.setdefault("ncol", 3)
    else:
        raise ValueError(f"where must be 'right' or 'below', got {where!r}")
    kw.setdefault("borderaxespad", 0.0)
    kw.setdefault("frameon", False)
    return ax.legend(**kw)


_RASTER_ONLY = contextvars.ContextVar("raster_only", default=False)


@contextlib.contextmanager
def raster_only():
    """Within this block `save` writes the PNG only (no PDF): a preview that
    nobody will put in a paper need not pay for the vector copies."""
    token = _RASTER_ONLY.set(True)
    try:
        yield
    finally:
        _RASTER_ONLY.reset(token)


#: An artist drawing more than this many markers, paths or vertices is
#: embedded in the PDF as an image at `DPI` (axes, text, legends and colour
#: bars stay vector): thousands of lattice sites as vector markers make a
#: PDF slow to write and to open, and no reader edits them one by one.
RASTER_ABOVE = 2000


def _rasterize_dense(fig) -> None:
    """Mark the figure's dense artists (scatter of many sites, a mesh's
    lines, filled contours of many paths) to be rasterised in vector output."""
    for ax in fig.axes:
        for art in list(ax.collections) + list(ax.lines):
            if hasattr(art, "get_offsets"):
                n = max(len(art.get_offsets()), sum(len(p.vertices) for p in art.get_paths()))
            else:
                n = len(art.get_xydata())
            if n > RASTER_ABOVE:
                art.set_rasterized(True)


def save(fig, path, vector: bool = True, dpi: int = DPI) -> Path:
    """Write `path` (PNG at `dpi`) and, if `vector` (and not within
    `raster_only`), the PDF beside it; close the figure. Returns the PNG's
    path (the PDF is ``path.with_suffix('.pdf')``)."""
    plt = headless().pyplot
    path = Path(path)
    vector = vector and not _RASTER_ONLY.get()
    try:
        with plt.rc_context(RC):
            with atomic_path(path) as tmp:
                fig.savefig(tmp, dpi=dpi, format=path.suffix[1:] or "png")
            if vector:
                _rasterize_dense(fig)
                with atomic_path(path.with_suffix("." + VECTOR)) as tmp:
                    fig.savefig(tmp, format=VECTOR, dpi=dpi)
    finally:
        plt.close(fig)
    return path


def save_whole(fig, path, **kw) -> Path:
    """Write `fig` to `path` as drawn (no house style, no tight box: the
    figure's own size, e.g. a thumbnail's; `kw` goes to ``savefig``),
    atomically; close the figure."""
    plt = headless().pyplot
    try:
        with atomic_path(path) as tmp:
            fig.savefig(tmp, **kw)
    finally:
        plt.close(fig)
    return Path(path)


def saved_files(png: Path) -> list[Path]:
    """The files `save` (with its vector default) wrote for the PNG `png`."""
    png = Path(png)
    return [png] if _RASTER_ONLY.get() else [png, png.with_suffix("." + VECTOR)]
