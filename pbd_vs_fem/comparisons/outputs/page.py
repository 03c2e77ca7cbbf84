"""The report's page: HTML and Markdown built side by side, with the key
conclusions and contents at the top, long tables collapsed (their CSV
linked) and figures embedded small (linked to their full files)."""

from __future__ import annotations

import base64
import csv
import html
import io as _io
import re
from pathlib import Path

from PIL import Image

from ...io import write_text

#: Tables longer than this are collapsed (<details>), with the full CSV linked.
LONG_TABLE = 20
#: Width in pixels and palette of the figures embedded in report.html (each
#: links to its full-resolution PNG and PDF beside the report). The palette
#: comes from an octree over the reduced image, which gives the few strongly
#: coloured pixels (red leaders, gold frame) entries of their own; a median
#: cut at 32 colours spent them on the white and grey majority and turned
#: the red leaders brown, at a third more bytes. Measured: the default
#: report's 132 figures embed in 2.22 MB, the page 2 426 396 bytes (3 078 382
#: with the median cut); tests/comparisons/test_report_page.py bounds the
#: bytes per figure on the quick report.
EMBED_WIDTH = 560
EMBED_COLOURS = 64


def slug(text: str) -> str:
    return re.sub(r"[^a-z0-9]+", "-", text.lower()).strip("-")


def embedded_png(path: Path) -> bytes:
    """The figure reduced to `EMBED_WIDTH` pixels and an `EMBED_COLOURS`-entry
    palette (octree, no dithering): the page stays light, the full figure is
    one click away."""
    width = EMBED_WIDTH
    with Image.open(path) as im:
        im = im.convert("RGB")
        if im.width > width:
            im = im.resize((width, max(1, round(im.height * width / im.width))), Image.LANCZOS)
        im = im.quantize(colors=EMBED_COLOURS, method=Image.Quantize.FASTOCTREE, dither=Image.Dither.NONE)
        buf = _io.BytesIO()
        im.save(buf, format="PNG", optimize=True)
    return buf.getvalue()


class Page:
    """Builds the HTML and the Markdown side by side.

    The page opens with the key conclusions (each linking to its section)
    and a table of contents; long tables are collapsed with their full CSV
    linked; figures are embedded small, linked to their full files.
    """

    def __init__(self, out: Path):
        self.out = out
        self.h: list[str] = []
        self.m: list[str] = []
        self.toc: list[tuple[int, str, str]] = []
        self.conclusions: list[tuple[str, str]] = []
        self.title = ""
        self.intro: list[str] = []

    def heading(self, text, level=2) -> str:
        anchor = slug(text)
        if level == 1:
            self.title = text
            return anchor
        self.toc.append((level, text, anchor))
        self.h.append(f'<h{level} id="{anchor}">{html.escape(text)}</h{level}>')
        self.m.append(f'<a id="{anchor}"></a>\n\n' + "#" * level + " " + text + "\n")
        return anchor

    def conclude(self, text: str, anchor: str):
        """A key conclusion for the top of the page, linking to section `anchor`."""
        self.conclusions.append((text, anchor))

    def para(self, text):
        self.h.append(f"<p>{html.escape(text)}</p>")
        self.m.append(text + "\n")

    def bullets(self, items):
        self.h.append("<ul>" + "".join(f"<li>{html.escape(s)}</li>" for s in items) + "</ul>")
        self.m.append("".join(f"- {s}\n" for s in items))

    def table(self, head, rows, name: str | None = None):
        """A table; one longer than `LONG_TABLE` rows is collapsed and, with
        `name`, written in full to ``tables/NAME.csv`` and linked."""
        rows = [list(r) for r in rows]
        th = "".join(f"<th>{html.escape(str(c))}</th>" for c in head)
        tr = "".join("<tr>" + "".join(f"<td>{html.escape(str(c))}</td>" for c in r) + "</tr>" for r in rows)
        table = f"<table><thead><tr>{th}</tr></thead><tbody>{tr}</tbody></table>"
        md = ["| " + " | ".join(map(str, head)) + " |", "|" + "---|" * len(head)]
        md += ["| " + " | ".join(str(c).replace("|", "/") for c in r) + " |" for r in rows]
        md_table = "\n".join(md) + "\n"
        if len(rows) <= LONG_TABLE:
            self.h.append(table)
            self.m.append(md_table)
            return
        link_h = link_m = ""
        if name:
            buf = _io.StringIO()
            w = csv.writer(buf, lineterminator="\n")
            w.writerow(head)
            w.writerows(rows)
            rel = f"tables/{name}.csv"
            write_text(self.out / rel, buf.getvalue())
            link_h = f' — <a href="{rel}">full table as CSV</a>'
            link_m = f" — [full table as CSV]({rel})"
        summary = f"{len(rows)} rows (click to show)"
        self.h.append(f"<details><summary>{summary}</summary>{table}</details><p class='note'>"
                      f"{len(rows)} rows{link_h}</p>")
        self.m.append(f"<details><summary>{summary}</summary>\n\n{md_table}\n</details>\n\n{len(rows)} rows{link_m}\n")

    def figures(self, paths, caption=None):
        imgs = []
        for p in paths:
            p = Path(p)
            rel = p.relative_to(self.out).as_posix()
            data = base64.b64encode(embedded_png(p)).decode("ascii")
            pdf = p.with_suffix(".pdf")
            title = "full resolution" + (" (PDF beside it)" if pdf.exists() else "")
            imgs.append(f'<a href="{html.escape(rel)}" title="{title}"><img src="data:image/png;base64,{data}" '
                        f'alt="{html.escape(p.stem)}"></a>')
        cap = f"<figcaption>{html.escape(caption)}</figcaption>" if caption else ""
        self.h.append(f'<figure class="row">{"".join(imgs)}{cap}</figure>')
        rel = [Path(p).relative_to(self.out).as_posix() for p in paths]
        self.m.append(" ".join(f"![{Path(r).stem}]({r})" for r in rel) + (f"\n\n*{caption}*" if caption else "") + "\n")

    def _front(self) -> tuple[str, str]:
        """The opening: title, intro, key conclusions, contents."""
        h = [f"<h1>{html.escape(self.title)}</h1>"] + [f"<p>{html.escape(t)}</p>" for t in self.intro]
        m = [f"# {self.title}\n"] + [t + "\n" for t in self.intro]
        if self.conclusions:
            h.append('<h2 id="key-conclusions">Key conclusions</h2><ul class="conclusions">' + "".join(
                f'<li>{html.escape(t)} <a href="#{s}">→ section</a></li>' for t, s in self.conclusions) + "</ul>")
            m.append("## Key conclusions\n\n" + "".join(f"- {t} ([section](#{s}))\n" for t, s in self.conclusions))
        items_h, items_m = [], []
        for level, text, anchor in self.toc:
            if level > 3:
                continue
            items_h.append(f'<li class="l{level}"><a href="#{anchor}">{html.escape(text)}</a></li>')
            items_m.append("  " * (level - 2) + f"- [{text}](#{anchor})\n")
        h.append('<nav><h2 id="contents">Contents</h2><ul class="toc">' + "".join(items_h) + "</ul></nav>")
        m.append("## Contents\n\n" + "".join(items_m))
        return "\n".join(h), "\n".join(m)

    def html(self, title) -> str:
        css = (
            "body{font-family:sans-serif;max-width:1200px;margin:2em auto;padding:0 1em;color:#222}"
            "table{border-collapse:collapse;font-size:12px;margin:0.5em 0}"
            "td,th{border:1px solid #bbb;padding:2px 6px;text-align:right}"
            "th{background:#eee}figure.row{display:flex;flex-wrap:wrap;gap:6px;margin:0.5em 0}"
            "figure.row a{max-width:49%}figure.row a:only-of-type{max-width:70%}"
            "figure.row img{width:100%;height:auto;border:1px solid #ddd}"
            "figcaption{width:100%;font-size:12px;color:#555}h2{border-bottom:1px solid #ccc}"
            "ul.toc{columns:2;font-size:13px}ul.toc li.l3{margin-left:1.5em;font-size:12px}"
            "ul.conclusions li{margin:0.3em 0}details{margin:0.5em 0}summary{cursor:pointer;color:#036}"
            "p.note{font-size:12px;color:#555}"
        )
        front, _ = self._front()
        return (f"<!DOCTYPE html>\n<html><head><meta charset='utf-8'><title>{html.escape(title)}</title>"
                f"<style>{css}</style></head><body>\n{front}\n" + "\n".join(self.h) + "\n</body></html>\n")

    def markdown(self) -> str:
        _, front = self._front()
        return front + "\n" + "\n".join(self.m)
