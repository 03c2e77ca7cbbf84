"""The bulk table of docs/model.md: the bulk constants of every lattice x
neighbourhood x linear rule (`stencil.bulk_tensor` on a probe square)."""

from __future__ import annotations

import math

from ...case import COORDINATION, Neighbours, Rule
from ...pbd import build_model
from ..measures.stencil import VOIGT, bulk_tensor, probe_case
from .sweep import LATTICE_PARAMS

#: The configurations of the bulk table in docs/model.md (the calibration's lattices).
BULK_RULES = (("barycentre", Rule()), ("barycentre literal", Rule(anchored=False)), ("poisson K = 0.01", Rule("poisson", K=0.01)))


def bulk_table(lattices=None) -> list[dict]:
    """The bulk constants of every lattice x neighbourhood (k = CN, CN - 1,
    second shell) x linear rule, on a 16-unit probe square."""
    rows = []
    for name, lat in (lattices or LATTICE_PARAMS).items():
        cn = COORDINATION[name]
        for nb_label, nb in (("cn", Neighbours()), ("cn-1", Neighbours(k=cn - 1)), ("2nd-shell", Neighbours(second_shell=True))):
            for rule_label, rule in BULK_RULES:
                b = bulk_tensor(build_model(probe_case(lat, nb, rule)))
                rows.append({"lattice": name, "neighbourhood": nb_label, "k": nb.k or cn, "rule": rule_label,
                             **b.C, "nu_bulk": b.nu_bulk, "elastic_distance": b.elastic_distance,
                             "anisotropy": b.anisotropy, "reciprocity": b.reciprocity, "flags": b.flags or "elastic"})
    return rows


def bulk_table_markdown(rows) -> str:
    """The bulk table as Markdown (3 decimals)."""
    head = ("lattice", "neighbours", "k", "rule", *VOIGT, "ν_bulk", "elastic distance", "anisotropy", "flags")
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    short = {"zeroth-order term: a rigid translation is not an equilibrium": "translation",
             "first-order term: the stencil is not centrosymmetric": "first order",
             "constant source: the undeformed lattice is not at rest": "drifts",
             "not reciprocal: D_xy != D_yx, no symmetric C": "not reciprocal",
             "site-dependent: the operator changes across the body": "site-dependent",
             "not elastic: D is no Navier operator": "not elastic"}

    def f(v):
        return "–" if not math.isfinite(v) else f"{round(v, 3) + 0.0:.3f}"

    for r in rows:
        flags = ", ".join(short.get(x, x) for x in r["flags"].split("; "))
        lines.append("| " + " | ".join([r["lattice"], r["neighbourhood"], str(r["k"]), r["rule"],
                                        *(f(r[c]) for c in VOIGT), f(r["nu_bulk"]), f(r["elastic_distance"]),
                                        f(r["anisotropy"]), flags]) + " |")
    return "\n".join(lines) + "\n"
