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
  alone, for previews such as the quick report).

Lengths are in lattice units (the lattice spacing a = 1 unless a case says
otherwise); displacements and errors are divided by d, the largest leader
displacement, where the label says "/ d".
"""

from __future__ import annotations

import collections
import contextlib
import contextvars
from pathlib import Path


def headless() -> None:
    """Draw off screen unless the caller chose a backend already (importing
    the figure code leaves the backend alone; drawing picks Agg)."""
    import matplotlib

    matplotlib.use("Agg", force=False)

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
    import matplotlib.pyplot as plt

    with plt.rc_context(RC):
        yield


def figure(nrows: int = 1, ncols: int = 1, **kw):
    """`plt.subplots` in the house style (constrained layout unless asked)."""
    headless()
    import matplotlib.pyplot as plt

    kw.setdefault("layout", "constrained")
    with plt.rc_context(RC):
        return plt.subplots(nrows, ncols, **kw)


#: A body wider than this times its height is drawn in flat panels, whose
#: y axis gets the short label.
WIDE = 3.0


def is_wide(points) -> bool:
    """Whether a body (its points, (N, 2)) is drawn in flat panels."""
    import numpy as np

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


def panel_columns(n: int, aspect: float, width: float = PAGE_WIDTH) -> int:
    """How many of `n` panels, each `aspect` (width / height) wide, share a
    row of a figure `width` inches wide: of the counts whose panels are at
    least `MIN_PANEL_HEIGHT` high and whose figure fits `PAGE_HEIGHT`, the
    one leaving the fewest empty cells, then the most columns; failing that
    the fewest columns that fit the page with panels at least
    `LOW_PANEL_HEIGHT` high; 1 where none does (long bars stack)."""
    counts = range(1, min(n, MAX_COLUMNS) + 1)

    def height(c):
        return -(-n // c) * (_panel_height(c, aspect, width) + _ROW_GAP) + 0.6

    fits = [c for c in counts if _panel_height(c, aspect, width) >= MIN_PANEL_HEIGHT and height(c) <= PAGE_HEIGHT]
    if fits:
        return min(fits, key=lambda c: (-(-n // c) * c - n, -c))
    low = [c for c in counts if _panel_height(c, aspect, width) >= LOW_PANEL_HEIGHT and height(c) <= PAGE_HEIGHT]
    return min(low) if low else 1


def panel_grid(n: int, span, colour_bar: bool = True, width: float = PAGE_WIDTH):
    """A figure `width` inches wide with a grid of `n` panels, each to show
    `span` (dx, dy) at equal aspect; its height follows from the panels'
    aspect (`fit_panels` makes it exact once the panels are drawn). The
    caller gives every panel the same limits: one x and one y scale. (The
    axes are not shared: matplotlib then measures each axis's tick labels
    against every sibling's at each layout, an eight-panel figure's layout
    cost three times over, measured.) Returns (fig, axes (rows, cols))."""
    dx, dy = (max(float(v), 1e-12) for v in span)
    ncol = panel_columns(n, dx / dy, width)
    nrow = -(-n // ncol)
    panel = _panel_height(ncol, dx / dy, width + (0.0 if colour_bar else 0.6))
    return figure(nrow, ncol, figsize=(width, nrow * (panel + _ROW_GAP) + 0.6), squeeze=False)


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


def fit_panels(fig, panels, rounds: int = 2) -> None:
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
    for _ in range(rounds):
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


def thumbnail_dpi(fig, width: int = THUMBNAIL_WIDTH) -> int:
    """The resolution (72 at least) at which `fig`, saved whole (no tight
    box), is at least `width` pixels wide."""
    return max(72, int(-(-(width + 0.5) // fig.get_figwidth())))


def coordinate_labels(ax, configuration: str = "reference", unit: str = UNIT, compact: bool = False) -> None:
    """Label x and y as coordinates of the reference or deformed configuration.

    `compact` (flat panels of a long specimen, too low for a long y label)
    puts both names and the unit under the x axis and leaves "y" beside.
    """
    if configuration not in ("reference", "deformed"):
        raise ValueError(f"configuration must be 'reference' or 'deformed', got {configuration!r}")
    if compact:
        ax.set_xlabel(f"{configuration} x; y likewise ({unit})")
        ax.set_ylabel("y")
    else:
        ax.set_xlabel(f"{configuration} x ({unit})")
        ax.set_ylabel(f"{configuration} y ({unit})")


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


#: zlib level of the PNGs (Pillow's default is 6). The pixels are the same
#: at every level; at 3 the comparison's four PNGs encode in 45 ms less
#: (of ~110 ms each, draw included) and are 1-13 % larger (measured:
#: 175 -> 186, 266 -> 268, 80 -> 91, 121 -> 131 kB); 1 was no faster.
PNG_COMPRESS_LEVEL = 3


def save(fig, path, vector: bool = True, dpi: int = DPI) -> Path:
    """Write `path` (PNG at `dpi`) and, if `vector` (and not within
    `raster_only`), the PDF beside it; close the figure. Returns the PNG's
    path (the PDF is ``path.with_suffix('.pdf')``)."""
    import matplotlib.pyplot as plt

    from .io import atomic_path

    path = Path(path)
    vector = vector and not _RASTER_ONLY.get()
    try:
        with plt.rc_context(RC):
            bbox = _settle(fig, dpi)
            fmt = path.suffix[1:] or "png"
            png = {"pil_kwargs": {"compress_level": PNG_COMPRESS_LEVEL}} if fmt == "png" else {}
            with atomic_path(path) as tmp:
                fig.savefig(tmp, dpi=dpi, format=fmt, bbox_inches=bbox, **png)
            if vector:
                _rasterize_dense(fig)
                vpath = path.with_suffix("." + VECTOR)
                with atomic_path(vpath) as tmp, _subsets_without_layout_tables():
                    fig.savefig(tmp, format=VECTOR, dpi=dpi, bbox_inches=bbox)
    finally:
        plt.close(fig)
    return path


#: OpenType layout tables: glyph substitution and positioning rules that a
#: text shaper reads. A PDF's text is already shaped (glyphs placed one by
#: one, through the CID-to-glyph map), so its embedded fonts never use them.
LAYOUT_TABLES = ("GSUB", "GPOS", "GDEF", "BASE", "JSTF", "MATH")


class _SubsetWithoutLayout:
    """`fontTools.subset` as matplotlib's PDF backend calls it, except that
    the fonts it loads for subsetting leave out `LAYOUT_TABLES`.

    Subsetting DejaVu Sans spends three quarters of its time reading and
    pruning its GSUB/GPOS tables (about 60 of 80 ms per font and PDF,
    measured), for tables no PDF reader consults. The glyphs, their
    metrics, cmap and names embedded are the same (tested)."""

    def __init__(self, module):
        self._module = module

    def __getattr__(self, name):
        return getattr(self._module, name)

    def load_font(self, fontfile, options, *args, **kw):
        options.drop_tables = list(options.drop_tables) + [t for t in LAYOUT_TABLES if t not in options.drop_tables]
        options.layout_features = []
        key = _font_key(fontfile, options, args, kw)
        if key is not None and _READY_FONTS.get(key):
            return _READY_FONTS[key].pop()
        font = self.load_lean(fontfile, options, *args, **kw)
        _LOADED.append((key, fontfile, options, font))
        return font

    def load_lean(self, fontfile, options, *args, **kw):
        """The font as fontTools loads it, less `LAYOUT_TABLES`."""
        font = self._module.load_font(fontfile, options, *args, **kw)
        # gone before subsetting starts: fontTools (4.69) reads and walks
        # GSUB/GPOS for its 64k-glyph layout check before it prunes the
        # dropped tables (2.4 of 20 ms per font and PDF, measured). The
        # legacy 'kern' table goes too where GPOS was there, as the
        # subsetter drops it then (unless told to keep it): the same font.
        drop = list(LAYOUT_TABLES)
        if "GPOS" in font and not getattr(options, "legacy_kern", False):
            drop.append("kern")
        for tag in drop:
            if tag in font:
                del font[tag]
        return font


#: Fonts loaded for subsetting ahead of use (`prepare_fonts`), by
#: `_font_key`; each is used once (the subsetter changes it).
_READY_FONTS: dict[tuple, list] = {}
#: (key, file, options, font) of the last fonts loaded for subsetting
#: (what `prepare_fonts` prepares copies of; a few, not every PDF's).
_LOADED: collections.deque = collections.deque(maxlen=4)


def _font_key(fontfile, options, args, kw):
    """What a font loaded for subsetting depends on: the file, the face and
    the loading options (None: a call `prepare_fonts` does not cover)."""
    if args or kw:
        return None
    return (str(fontfile), getattr(fontfile, "face_index", 0), options.font_number, options.recalc_bounds,
            options.recalc_timestamp, tuple(options.drop_tables))


def prepare_fonts(copies: int = 2) -> int:
    """Load, for each font subset since the last call (e.g. by a warm-up
    PDF), `copies` fonts ready for the next subsets, with the tables that
    subsetting read already decompiled; `_SubsetWithoutLayout.load_font`
    hands them out, one per subset. The subsets are byte for byte the same
    (tested); what moves is when the font file is read and parsed: into a
    painter's idle time (`pbd_vs_fem.painters`), about 12 ms a subset for
    DejaVu Sans (measured). Returns the number of fonts prepared."""
    from fontTools import subset

    seen, done = set(), 0
    loaded = list(_LOADED)
    _LOADED.clear()
    for key, fontfile, options, used in loaded:
        if key is None or key in seen:
            continue
        seen.add(key)
        tags = [t for t in used.tables if t != "GlyphOrder"]
        ready = _READY_FONTS.setdefault(key, [])
        while len(ready) < copies:
            font = _SubsetWithoutLayout(subset).load_lean(fontfile, options)
            font.getGlyphOrder()
            for tag in tags:
                if tag in font:
                    font[tag]
            ready.append(font)
            done += 1
    return done


@contextlib.contextmanager
def _subsets_without_layout_tables():
    """Within this block matplotlib's PDF backend subsets fonts through
    `_SubsetWithoutLayout` (left as it is where its internals differ)."""
    try:
        from matplotlib.backends import _backend_pdf_ps as pdfps
    except ImportError:  # pragma: no cover - another matplotlib
        yield
        return
    real = getattr(pdfps, "subset", None)
    if real is None or not hasattr(real, "load_font") or isinstance(real, _SubsetWithoutLayout):
        yield
        return
    pdfps.subset = _SubsetWithoutLayout(real)
    try:
        yield
    finally:
        pdfps.subset = real


#: Superscript digits and minus, for exponents written as plain text.
_SUPERSCRIPT = str.maketrans("-0123456789", "\u207b\u2070\u00b9\u00b2\u00b3\u2074\u2075\u2076\u2077\u2078\u2079")


def _log_formatter_class():
    import re

    import matplotlib.ticker as mticker

    class PlainLogFormatter(mticker.LogFormatterSciNotation):
        """matplotlib's log-axis labels (10^-1, 2 x 10^-1) written as plain
        text with superscript digits (10⁻¹, 2×10⁻¹) instead of mathtext: the
        same labels at the same ticks, without a TeX parse of every label at
        every draw (measured: the lag curve's three draws 0.25-0.3 s faster
        of about 0.4-1.0 s at load 2-3) and without mathtext's glyphs as a
        second font subset in the PDF. A label it cannot rewrite (a
        non-integer exponent) stays as matplotlib writes it."""

        _mathtext = re.compile(r"^\$\\mathdefault\{(?:([0-9.]+)\\times\s*)?([0-9.]+)\^\{(-?[0-9]+)\}\}\$$")

        def __call__(self, x, pos=None):
            s = super().__call__(x, pos)
            m = self._mathtext.match(s)
            if m is None:
                return s
            coeff, base, exp = m.groups()
            return (f"{coeff}\u00d7" if coeff else "") + base + exp.translate(_SUPERSCRIPT)

    return PlainLogFormatter


def plain_log_labels(fig) -> None:
    """Give every log axis of `fig` that carries matplotlib's default
    formatter `PlainLogFormatter`'s plain-text labels instead."""
    import matplotlib.ticker as mticker

    cls = _log_formatter_class()
    for ax in fig.axes:
        for axis in (ax.xaxis, ax.yaxis):
            for get, put in ((axis.get_major_formatter, axis.set_major_formatter),
                             (axis.get_minor_formatter, axis.set_minor_formatter)):
                f = get()
                if type(f) is mticker.LogFormatterSciNotation:
                    put(cls(base=f._base, labelOnlyBase=f.labelOnlyBase, minor_thresholds=f.minor_thresholds,
                            linthresh=f._linthresh))


def _settle(fig, dpi):
    """Lay `fig` out once (at the PNG's resolution) and freeze that layout;
    return the box `savefig.bbox` asks for (None: the whole figure).

    What each `savefig` would otherwise do again for each file: a draw to
    run the layout engine and find the tight box, then the real draw. The
    layout and box are the same for the PNG and the PDF (lengths in
    inches), so two files cost one layout pass and two real draws. The
    layout engine runs on its own, not inside a draw with rendering off
    (`Figure.draw_without_rendering`): that draw's walk over every artist
    after the layout changes nothing the box or the files depend on (the
    PNG is matplotlib's own, pixel for pixel: tested) and cost a quarter
    of the layout time (measured on the comparison's figures).
    """
    import matplotlib as mpl

    plain_log_labels(fig)
    tight = mpl.rcParams["savefig.bbox"] == "tight"
    engine = fig.get_layout_engine()
    if engine is None and not tight:
        return None
    old = fig.dpi
    try:
        fig.set_dpi(dpi)
        renderer = fig._get_renderer()
        draw_disabled = getattr(renderer, "_draw_disabled", None)
        if engine is not None and draw_disabled is not None:
            with draw_disabled():
                engine.execute(fig)
        else:  # no engine (the draw sets what the tight box measures), or no such switch
            fig.draw_without_rendering()
        bbox = fig.get_tightbbox(renderer).padded(mpl.rcParams["savefig.pad_inches"]) if tight else None
    finally:
        fig.set_dpi(old)
    # the layout found above stays; with no engine at all (not even the
    # 'none' placeholder) savefig skips its own layout draw
    with mpl.rc_context({"figure.autolayout": False, "figure.constrained_layout.use": False}):
        fig.set_layout_engine(None)
    return bbox


def saved_files(png: Path, vector: bool = True) -> list[Path]:
    """The files `save` wrote for the PNG `png`."""
    png = Path(png)
    return [png, png.with_suffix("." + VECTOR)] if vector and not _RASTER_ONLY.get() else [png]
