"""The marked numbers of the README and docs/*.md and the file they come
from: where they live, how a value becomes its text, and how a document's
marked texts are checked against the file and rewritten from it
(`numbers` computes the file).

A marked number is ``<!--#key-->text<!--/-->``: the key names an entry of
``docs/numbers.json``, the text must be that entry's ``text``.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

#: The published file and the README of a source checkout.
ROOT = Path(__file__).resolve().parents[3]
PATH = ROOT / "docs" / "numbers.json"
README = ROOT / "README.md"
#: The documents whose marked numbers come from the file: the README and
#: every page of docs/.
DOCUMENTS = (README, *sorted((ROOT / "docs").glob("*.md")))
#: A marked number: <!--#key-->text<!--/-->.
MARK = re.compile(r"<!--#([A-Za-z0-9_.\-]+)-->(.*?)<!--/-->", re.S)

_SUP = str.maketrans("-0123456789", "⁻⁰¹²³⁴⁵⁶⁷⁸⁹")


def fmt(value, spec: str) -> str:
    """`value` as README text. Specs: ``sig:N`` (N significant figures),
    ``fixed:N`` (N decimals), ``pct:N`` (100 x value, N significant),
    ``thousands`` (rounded to the nearest thousand, thin-spaced groups),
    ``int``, ``sci:N`` (N significant, as a·10ⁿ)."""
    kind, _, n = spec.partition(":")
    v = float(value)
    if not math.isfinite(v):
        return "n/a"
    if kind == "sig":
        return f"{v:.{int(n)}g}"
    if kind == "fixed":
        return f"{v + 0.0:.{int(n)}f}"
    if kind == "pct":
        return f"{100 * v:.{int(n)}g}"
    if kind == "int":
        return str(int(round(v)))
    if kind == "thousands":
        return f"{int(round(v / 1000.0)) * 1000:,}".replace(",", " ")
    if kind == "sci":
        m, e = f"{v:.{int(n) - 1}e}".split("e")
        return f"{m}·10{str(int(e)).translate(_SUP)}"
    raise ValueError(f"unknown number format {spec!r}; accepted: sig:N, fixed:N, pct:N, int, thousands, sci:N")


def entry(value, spec: str, condition: str) -> dict:
    """A numbers-file entry: `value` (None where not finite), its `format`
    spec, its `text` (`fmt`) and the `condition` it holds under."""
    value = None if value is None or not math.isfinite(float(value)) else float(value)
    return {"value": value, "format": spec, "text": fmt(math.nan if value is None else value, spec),
            "condition": condition}


def marked(text: str) -> list[tuple[str, str]]:
    """The (key, text) pairs marked in `text`, in order."""
    return [(m.group(1), m.group(2)) for m in MARK.finditer(text)]


def mismatches(readme, numbers: dict) -> list[str]:
    """Lines naming each marked number whose text is not the file's, each
    marker with no entry, and each entry no document uses. `readme` is one
    document's text or a dict name -> text of several."""
    docs = {"README": readme} if isinstance(readme, str) else dict(readme)
    out = []
    used = set()
    for name, text_of_doc in docs.items():
        for key, text in marked(text_of_doc):
            used.add(key)
            if key not in numbers:
                out.append(f"{name} marks {key!r}, which the numbers file does not hold")
            elif text != numbers[key]["text"]:
                out.append(f"{name} {key}: {text!r}, numbers file {numbers[key]['text']!r}")
    where = "the README" if len(docs) == 1 else "any document"
    out += [f"numbers file entry {k!r} is not used in {where}" for k in numbers if k not in used]
    return out


def sync(readme: str, numbers: dict) -> str:
    """`readme` with every marked text replaced by the file's."""
    return MARK.sub(lambda m: f"<!--#{m.group(1)}-->{numbers[m.group(1)]['text'] if m.group(1) in numbers else m.group(2)}<!--/-->",
                    readme)
