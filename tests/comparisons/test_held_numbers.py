"""The held square's published numbers (docs/numbers.json, ``held.*``: the
table of docs/model.md, "Refinement on a held square") are what the code
computes at the published spacings and FEM mesh (`refinement.HELD_SPACINGS`,
`refinement.HELD_H`), and they say what the documents say of them. The
refinements run once for the module (both elastic rules against FEM of
their own energy, the linear rule against neo-Hookean FEM)."""

import json
import math

import numpy as np
import pytest

from pbd_vs_fem.comparisons.outputs import marked_numbers as mn, numbers as nb
from pbd_vs_fem.comparisons.studies import refinement as R

NUMBERS = json.loads(mn.PATH.read_text(encoding="utf-8"))
HELD = {k: e for k, e in NUMBERS.items() if k.startswith("held.")}


@pytest.fixture(scope="module")
def held():
    return nb.held_numbers(nb.held_runs())


def test_the_held_squares_numbers_are_recomputed(held):
    assert set(held) == set(HELD)
    for k, e in held.items():
        assert math.isclose(e["value"], HELD[k]["value"], rel_tol=1e-4), (k, e["value"], HELD[k]["value"])
        assert e["condition"] == HELD[k]["condition"], k


def test_the_file_holds_every_published_spacing():
    n = [round(1 / a) for a in R.HELD_SPACINGS]
    assert [HELD[f"held.sites_{k}"]["value"] for k in n] == [(k + 1) ** 2 for k in n]
    for name in nb.HELD_RUNS:
        assert all(f"held.{name}.error_{k}" in HELD for k in n), name
    assert all(f"1/{round(1 / R.HELD_H)}" in e["condition"] for k, e in HELD.items() if ".error_" in k)


def test_the_published_orders_are_second_order_where_the_strips_are_not():
    """model.md: both rules converge at O(a²) on the held square, the
    neo-Hookean one near 2 from the coarsest spacing (the clamped strip's:
    1.63, 1.75, 1.78), the linear one's order rising towards 2; the linear
    rule's distance from neo-Hookean FEM does not fall with a."""
    n = [round(1 / a) for a in R.HELD_SPACINGS]
    neo = [HELD[f"held.neo_hookean.order_{k}"]["value"] for k in n[1:]]
    lin = [HELD[f"held.linear.order_{k}"]["value"] for k in n[1:]]
    assert all(1.9 < o < 2.1 for o in neo), neo
    assert lin == sorted(lin) and 1.9 < lin[-1] < 2.1, lin
    cross = [HELD[f"held.linear_vs_neo_hookean.error_{k}"]["value"] for k in n]
    assert cross[-1] > 0.5 * cross[0] and cross[-1] > 100 * HELD[f"held.neo_hookean.error_{n[-1]}"]["value"]
    assert HELD["held.map.green_strain_max"]["value"] > 0.5  # finite strain, not a linearisation's range


def test_map_strain_reads_an_affine_maps_gradient_and_green_strain():
    G = np.array([[0.3, 0.2], [-0.1, 0.15]])
    gradient, green = nb.map_strain(lambda q: np.asarray(q) @ G.T, n=5)
    F = np.eye(2) + G
    assert gradient == pytest.approx(0.3, abs=1e-8)
    assert green == pytest.approx(np.linalg.eigvalsh(0.5 * (F.T @ F - np.eye(2))).max(), abs=1e-8)
