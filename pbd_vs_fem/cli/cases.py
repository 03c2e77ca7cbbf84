"""`pbd-vs-fem cases`: the catalogue listed, or one case printed as a case file."""

from __future__ import annotations

import re
import sys

from ..casefile import dumps
from ..catalogue import CASES, get_case
from .common import describe


def first_sentence(text: str) -> str:
    # a sentence ends at ". " -- but not at the "Fig. 2" of a figure number
    s = re.split(r"(?<!\bFig)(?<!\bFigs)\.\s", text, maxsplit=1)[0].strip()
    return s if s.endswith(".") else s + "."


def add_parser(sub) -> None:
    c = sub.add_parser("cases", help="list the catalogue's cases, or print one as a TOML case file", **describe(
        "List every case of the catalogue (the paper's shear, tensile and ASTM D638 runs) with a one-line "
        "description, or print one as a TOML case file to start a case of your own from. Writes no file.",
        "pbd-vs-fem cases --show astm_square > my_case.toml"))
    c.add_argument("--show", metavar="NAME", help="print the case NAME as TOML")
    c.set_defaults(func=command)


def command(args) -> int:
    if args.show:
        sys.stdout.write(dumps(get_case(args.show)))
        return 0
    width = max(map(len, CASES))
    for name, case in CASES.items():
        print(f"{name:<{width}}  {first_sentence(case.description)}")
    return 0
