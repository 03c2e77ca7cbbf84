"""Every link of the README and of docs/*.md to a file of the project
resolves: the file exists and, where the link names a section
(``page.md#section``), the page has a heading of that name, spelled as
GitHub spells a heading's anchor."""

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
#: [text](target) and ![alt](target), the target up to a space or ')'.
LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)[^)]*\)")
FENCE = re.compile(r"^```.*?^```", re.S | re.M)


def anchor(heading: str) -> str:
    """GitHub's anchor of a heading: lower case, markup and punctuation
    dropped (letters of any script, digits, '_' and '-' kept), each space a
    '-'."""
    text = re.sub(r"\[([^\]]*)\]\([^)]*\)", r"\1", heading).replace("`", "")
    return re.sub(r"[^\w\- ]", "", text.strip().lower()).replace(" ", "-")


def anchors(page: Path) -> set[str]:
    text = FENCE.sub("", page.read_text(encoding="utf-8"))
    return {anchor(m.group(1)) for m in re.finditer(r"^#{1,6}\s+(.+?)\s*$", text, re.M)}


def links(page: Path) -> list[str]:
    text = FENCE.sub("", page.read_text(encoding="utf-8"))
    return [t for t in LINK.findall(text) if not re.match(r"[a-z]+:", t)]


def broken(page: Path) -> list[str]:
    out = []
    for target in links(page):
        file, _, section = target.partition("#")
        dest = (page.parent / file).resolve() if file else page
        if not dest.exists():
            out.append(f"{page.name}: {target}: no file {dest.relative_to(ROOT) if dest.is_relative_to(ROOT) else dest}")
        elif section and dest.suffix == ".md" and section not in anchors(dest):
            out.append(f"{page.name}: {target}: {dest.name} has no heading #{section}")
    return out


def test_the_anchor_is_githubs():
    assert anchor("The rule's continuum limit, and the error split") == "the-rules-continuum-limit-and-the-error-split"
    assert anchor("The `elastic` rule (beyond the paper)") == "the-elastic-rule-beyond-the-paper"
    assert anchor("The paper's asymmetric dog-bone (Figs. 20–21)") == "the-papers-asymmetric-dog-bone-figs-2021"
    assert anchor("How large K may be (the Poisson rule's inversion bound)") == \
        "how-large-k-may-be-the-poisson-rules-inversion-bound"


def test_a_broken_link_is_found(tmp_path):
    (tmp_path / "a.md").write_text("# Top\n\n[ok](b.md#part) [self](#top) [gone](c.md) [no part](b.md#none)\n"
                                   "```\n[in code](d.md)\n```\n[web](https://example.org/x.md)\n", encoding="utf-8")
    (tmp_path / "b.md").write_text("## Part\n", encoding="utf-8")
    got = broken(tmp_path / "a.md")
    assert len(got) == 2 and "c.md" in got[0] and "#none" in got[1]


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.name)
def test_every_link_resolves(page):
    assert broken(page) == []


def test_the_readme_points_to_each_page_and_its_figure():
    readme = links(ROOT / "README.md")
    for name in ("guide.md", "results.md", "model.md", "cli.md", "design.md"):
        assert f"docs/{name}" in {t.partition("#")[0] for t in readme}, name
    image = ROOT / "docs" / "images" / "astm_square_overlay.png"
    assert "docs/images/astm_square_overlay.png" in readme
    assert image.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and image.stat().st_size < 200_000


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.name)
def test_no_line_starts_with_a_numbers_marker(page):
    """A line that starts with an HTML comment opens a raw HTML block in
    Markdown: the rest of that line (its links, its emphasis) is shown as
    written, and inside a list it ends the item's paragraph. A marked
    number therefore never starts a line."""
    text = FENCE.sub("", page.read_text(encoding="utf-8"))
    assert [n for n, line in enumerate(text.splitlines(), 1) if line.lstrip().startswith("<!--#")] == []
