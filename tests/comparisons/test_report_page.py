"""The report as a reader meets it: conclusions first, a table of contents,
long tables collapsed, a light page, nothing cited outside the repository,
and (where Chromium is installed) the page as a browser lays it out."""

import re
import shutil
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
#: The default report must stay under this (the quick one far under it).
MAX_BYTES = 3_000_000
#: The embedded figures' mean and largest size (base64 bytes) on the quick
#: report: the default report embeds about 130 figures of the same kinds,
#: so at this mean its figures take about 2.3 MB of its MAX_BYTES.
MEAN_FIGURE_BYTES = 18_000
MAX_FIGURE_BYTES = 45_000


@pytest.mark.xdist_group("quick_report")
def test_the_report_opens_with_linked_conclusions_and_contents(quick_report):
    html = (quick_report / "report.html").read_text()
    md = (quick_report / "report.md").read_text()
    ids = set(re.findall(r'id="([^"]+)"', html))
    body = html[html.index("<body>"):]
    # the first heading after the title is the conclusions, then the contents
    heads = re.findall(r"<h2 id=\"([^\"]+)\"", body)
    assert heads[:2] == ["key-conclusions", "contents"]
    concl = body[body.index('id="key-conclusions"'):body.index('id="contents"')]
    links = re.findall(r'href="#([^"]+)"', concl)
    assert len(links) >= 4 and set(links) <= ids  # each conclusion links to a section that exists
    assert re.search(r"error RMS \d", concl) and "ν_fit" in concl  # computed numbers, not boilerplate
    toc = body[body.index('id="contents"'):body.index("</nav>")]
    toc_links = re.findall(r'href="#([^"]+)"', toc)
    section_ids = re.findall(r'<h[23] id="([^"]+)"', body[body.index("</nav>"):])
    assert toc_links == section_ids  # every section listed, in order, and nothing else
    assert md.index("## Key conclusions") < md.index("## Contents") < md.index("## Main case")
    assert "took" in body[:body.index('id="key-conclusions"')] and " s to build" in html  # how long it takes


@pytest.mark.xdist_group("quick_report")
def test_long_tables_are_collapsed_and_the_page_is_light(quick_report, monkeypatch):
    from pbd_vs_fem.comparisons.outputs import page

    html = (quick_report / "report.html").read_text()
    for table in re.findall(r"<table>.*?</table>", html, flags=re.S):
        rows = table.count("<tr>") - 1
        if rows > page.LONG_TABLE:
            pytest.fail(f"a {rows}-row table is shown open")
    size = (quick_report / "report.html").stat().st_size
    assert size < MAX_BYTES / 2, size
    for img in re.findall(r'data:image/png;base64,([A-Za-z0-9+/=]+)', html):
        assert len(img) * 3 / 4 < 200_000  # each embedded figure is small ...
    for href in re.findall(r'<a href="([^"#][^"]*)"', html):
        assert (quick_report / href).is_file(), href  # ... and links to its full file
    for name in ("CASES.md", "seeds", "shared/"):
        assert name not in html and name not in (quick_report / "report.md").read_text()


def _embedded(html):
    """(linked full PNG, embedded PNG bytes) of every embedded figure."""
    import base64

    pairs = re.findall(r'<a href="([^"]+)" title="[^"]*"><img src="data:image/png;base64,([A-Za-z0-9+/=]+)"', html)
    assert pairs and len(pairs) == html.count("data:image/png;base64,")
    return [(href, base64.b64decode(data)) for href, data in pairs]


@pytest.mark.xdist_group("quick_report")
def test_embedded_figures_are_small_and_keep_their_colours(quick_report):
    import io

    import numpy as np
    from PIL import Image

    from pbd_vs_fem.comparisons.outputs.page import EMBED_WIDTH

    html = (quick_report / "report.html").read_text()
    figs = _embedded(html)
    sizes = [4 * ((len(png) + 2) // 3) for _, png in figs]  # as base64 in the page
    assert np.mean(sizes) < MEAN_FIGURE_BYTES and max(sizes) < MAX_FIGURE_BYTES, (np.mean(sizes), max(sizes))
    red_seen = 0
    for href, png in figs:
        with Image.open(io.BytesIO(png)) as im:
            assert im.mode == "P" and im.width <= EMBED_WIDTH
            got = np.asarray(im.convert("RGB")).astype(int)
        with Image.open(quick_report / href) as full:
            full = full.convert("RGB")
            if full.width > EMBED_WIDTH:
                full = full.resize(im.size, Image.LANCZOS)
            want = np.asarray(full).astype(int)
        err = np.abs(got - want).max(axis=2)
        assert err.mean() < 4, href  # the palette copy is the figure
        strong = (want.max(axis=2) - want.min(axis=2)) > 100  # saturated colours: leaders, frame, data
        if strong.any():
            assert err[strong].max() <= 64, (href, int(err[strong].max()))
        red = (want[..., 0] > 200) & (want[..., 1] < 60) & (want[..., 2] < 60)
        if red.any():  # red stays red (a 32-colour median cut made it brown: errors over 100)
            red_seen += 1
            assert err[red].max() <= 50, (href, int(err[red].max()))
    assert red_seen >= 3  # the leaders are drawn red in several figures


def test_a_long_table_is_collapsed_with_its_csv(tmp_path):
    from pbd_vs_fem.comparisons.outputs.page import LONG_TABLE, Page

    doc = Page(tmp_path)
    doc.table(("a", "b"), [[i, i * i] for i in range(LONG_TABLE + 1)], name="squares")
    doc.table(("a",), [[1]], name="short")
    html = doc.html("t")
    assert html.count("<details>") == 1 and 'href="tables/squares.csv"' in html
    lines = (tmp_path / "tables" / "squares.csv").read_text().splitlines()
    assert lines[0] == "a,b" and lines[-1] == f"{LONG_TABLE},{LONG_TABLE ** 2}" and len(lines) == LONG_TABLE + 2
    assert not (tmp_path / "tables" / "short.csv").exists()


def _chromium():
    for name in ("chromium", "chromium-browser", "google-chrome", "chrome"):
        if shutil.which(name):
            return shutil.which(name)
    return None


@pytest.mark.xdist_group("quick_report")
def test_the_report_in_headless_chromium(quick_report, tmp_path):
    exe = _chromium()
    if exe is None:
        pytest.skip("Chromium is not installed (apt-get install -y chromium); the page layout is not checked")
    page = quick_report / "report.html"
    html = page.read_text()
    n_img = html.count("<img ")
    probe = quick_report / "probe.html"  # the report plus a script that reports its layout in the title
    probe.write_text(html.replace(
        "</body>", "<script>window.onload=()=>{const d=document.documentElement;document.title="
        "'H='+d.scrollHeight+' I='+[...document.images].filter(i=>i.complete&&i.naturalWidth>0).length}"
        "</script></body>"))
    flags = [exe, "--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking", "--no-first-run",
             f"--user-data-dir={tmp_path / 'profile'}", "--window-size=1280,1600"]
    dom = subprocess.run(flags + ["--virtual-time-budget=5000", "--dump-dom", probe.as_uri()],
                         capture_output=True, text=True, timeout=120).stdout
    m = re.search(r"<title>H=(\d+) I=(\d+)</title>", dom)
    assert m, dom[:300]
    height, loaded = int(m.group(1)), int(m.group(2))
    assert loaded == n_img >= 10  # every figure decodes
    assert 3000 < height < 40_000, height  # a page of sections, not a wall of tables
    shot = tmp_path / "report.png"
    subprocess.run(flags + [f"--screenshot={shot}", page.as_uri()], capture_output=True, timeout=120)
    assert shot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    probe.unlink()
