"""Regression baselines of displacement agreement on catalogue cases.

``tests/baselines/comparisons.json`` holds, per case, the `error_rms`,
`nu_fit`, `nu_gauge_pbd`, `error_rms_at_fit` and `energy_ratio_mean` (PE1
over the FEM strain energy at E = 1 and ν_fit) that `compare_case` gives
(lag curve off: it does not enter the displacement numbers, and the energy
ratio is then the one of the compared state). The regression test
recomputes them and checks them against the tolerances below.

Regenerate on purpose, after a change that is meant to move the numbers::

    python -m pbd_vs_fem.comparisons.outputs.baselines --write

and commit the new JSON with the reason in the message. Without
``--write`` the command prints the differences and writes nothing.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from ...catalogue import get_case
from ...io import write_text
from ..studies.compare import compare_case

#: Shear, tensile and ASTM cases over several lattices and rules.
BASELINE_CASES = (
    "shear_square",
    "shear_honeycomb",
    "shear_square_poisson",
    "shear_square_poisson_2g",
    "tensile_square_fracture",
    "tensile_hexagonal_fracture",
    "astm_square",
    "astm_rect_centred_cn5",
    "astm_honeycomb",
    "astm_square_poisson",
)
KEYS = ("error_rms", "nu_fit", "nu_gauge_pbd", "error_rms_at_fit", "energy_ratio_mean", "error_rms_lattice",
        "error_rms_model")
#: The baseline file of a source checkout (pass --path for another).
PATH = Path(__file__).resolve().parents[3] / "tests" / "baselines" / "comparisons.json"

#: Tolerances, and why.
#: - error_rms, nu_gauge_pbd: the PBD state is a sparse-LU solve (residual
#:   ~1e-14 relative) or a deterministic Jacobi run; the FEM field a sparse
#:   direct solve (~1e-13 relative) interpolated exactly. Only round-off
#:   that depends on the BLAS/SuperLU build and on summation order moves
#:   them, amplified by the conditioning of the two systems (~1e4 to 1e6
#:   on these meshes and lattices): 1e-7 relative plus 1e-10 absolute
#:   bounds that with a wide margin.
#: - nu_fit: Brent's bounded search stops within `xatol` = 1e-4 of the
#:   minimiser; a round-off change can move its path by up to one xatol on
#:   either side, so 2e-4 absolute. Where the minimum is at the edge of the
#:   search range the same holds.
#: - error_rms_at_fit: at an interior minimum the error curve is flat, so a
#:   change of ν_fit by δ moves it by about e'' δ^2 / 2 (≤ 1e-6 here); at a
#:   V-shaped minimum (an exactly matching continuum, error 0) by |e'| δ.
#:   1e-4 relative plus 1e-6 absolute covers both.
#: - energy_ratio_mean: taken at ν_fit, so a move of ν_fit by δ moves the
#:   FEM energy by (dW/dν) δ; |d ln W / dν| stays below 2 on these cases
#:   (W varies by less than a factor 2 over ν in [0, 0.5]), so 2e-4 on ν_fit
#:   is at most 4e-4 relative: 1e-3 relative. Where ν_fit is undefined (a
#:   rigid FEM motion) the ratio is null.
#: - error_rms_lattice: the PBD fixed point against the continuum limit's
#:   P2 sparse direct solve, both round-off only: 1e-7 relative, 1e-10 absolute.
#: - error_rms_model: the continuum limit against FEM at ν_fit, so it moves
#:   with ν_fit as error_rms_at_fit does: the same 1e-4 relative, 1e-6 absolute.
#: - Fracture cases: a bond breaks at a threshold crossing; a round-off
#:   change that flips one bond would change everything, and the test would
#:   rightly fail. The same tolerances apply.
TOLERANCES = {
    "error_rms": (1e-7, 1e-10),
    "nu_gauge_pbd": (1e-7, 1e-10),
    "nu_fit": (0.0, 2e-4),
    "error_rms_at_fit": (1e-4, 1e-6),
    "energy_ratio_mean": (1e-3, 1e-12),
    "error_rms_lattice": (1e-7, 1e-10),
    "error_rms_model": (1e-4, 1e-6),
}


def compute(names=BASELINE_CASES) -> dict:
    """The baseline numbers of each case (None where undefined)."""
    out = {}
    for name in names:
        m = compare_case(get_case(name), lag=False).metrics
        out[name] = {k: m.get(k) for k in KEYS}
    return out


def close(key: str, got, want) -> bool:
    """Whether `got` matches the baseline `want` within `TOLERANCES[key]`."""
    if want is None or got is None:
        return want is None and got is None
    rel, ab = TOLERANCES[key]
    return math.isclose(float(got), float(want), rel_tol=rel, abs_tol=ab)


def differences(got: dict, want: dict) -> list[str]:
    lines = []
    for case, vals in want.items():
        for k, w in vals.items():
            g = got.get(case, {}).get(k)
            if not close(k, g, w):
                lines.append(f"{case}.{k}: baseline {w!r}, now {g!r}")
    return lines


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m pbd_vs_fem.comparisons.outputs.baselines", description=__doc__.splitlines()[0])
    p.add_argument("--write", action="store_true", help="write the baselines to --path")
    p.add_argument("--path", type=Path, default=PATH, help=f"the baseline file (default: {PATH})")
    args = p.parse_args(argv)
    got = compute()
    if args.write:
        write_text(args.path, json.dumps(got, indent=2) + "\n")
        print(f"wrote {args.path}")
        return 0
    want = json.loads(args.path.read_text()) if args.path.exists() else {}
    diff = differences(got, want)
    print("\n".join(diff) if diff else "baselines match")
    return 1 if diff else 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
