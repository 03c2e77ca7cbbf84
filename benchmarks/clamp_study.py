"""Where the FEM clamp line lies: the study behind `continuum.CLAMP`.

    PYTHONPATH=. python benchmarks/clamp_study.py [--spacings 1 0.5]

For astm_square and astm_square_rectangle (the clamped rectangle), each
clamp convention ("box": the grip box as written; "sites": the outermost
leader column; "half": half a spacing beyond it) and lattice spacing:
ν_fit, the error left at it and its split (lattice / model form).
"""

import argparse

from pbd_vs_fem.catalogue import get_case
from pbd_vs_fem.comparisons.measures.continuum import CLAMPS
from pbd_vs_fem.comparisons.studies.clamp import clamp_study


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--spacings", type=float, nargs="+", default=[1.0, 0.5])
    ap.add_argument("--cases", nargs="+", default=["astm_square", "astm_square_rectangle"])
    args = ap.parse_args(argv)
    print("| case | a | clamp | ν_fit | error at ν_fit | lattice error | model-form error | ν_gauge PBD |")
    print("|---|---|---|---|---|---|---|---|")

    def show(r):
        print(f"| {r['case']} | {r['a']:g} | {r['clamp']} | {r['nu_fit']:.4f} | {r['error_rms_at_fit']:.4g} | "
              f"{r['error_rms_lattice']:.3g} | {r['error_rms_model']:.4g} | {r['nu_gauge_pbd']:.3g} |", flush=True)

    clamp_study([get_case(n) for n in args.cases], CLAMPS, tuple(args.spacings), progress=show)


if __name__ == "__main__":
    main()
