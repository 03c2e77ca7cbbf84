"""Steps to within a tolerance of the fixed point, Jacobi against Chebyshev.

For each case (default astm_square and astm_square_elastic) and each
relaxation method, the run with ``relaxation.tol`` (default 1e-3: RMS
distance over the followers, over the pull) and as many steps as Jacobi is
given (``--jacobi-steps``, default 150 000: Jacobi needs
~71 000 steps on astm_square, ~87 000 on astm_square_elastic); where the run does not arrive, the count extrapolated on the
slowest mode from the distance it left, log(tol / d) / log(rho). Prints the
spectrum, the steps, the distance and the wall time (with the machine load:
the wall time is a by-product, not the measure).

    python benchmarks/relaxation_steps.py [--tol 1e-3] [--jacobi-steps N] [CASE ...]
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
import time

from pbd_vs_fem import pbd
from pbd_vs_fem.case import Relaxation
from pbd_vs_fem.catalogue import get_case
from pbd_vs_fem.pbd import chebyshev


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("cases", nargs="*", default=["astm_square", "astm_square_elastic"])
    p.add_argument("--tol", type=float, default=1e-3)
    p.add_argument("--jacobi-steps", type=int, default=150_000)
    a = p.parse_args(argv)
    print(f"load {os.getloadavg()[0]:.2f}")
    for name in a.cases:
        base = get_case(name)
        model = pbd.build_model(base)
        spec = chebyshev.relaxation_spectrum(model, chebyshev.last_change(base) + 1)
        print(f"{name}: {model.n_sites} sites; {spec.describe()}")
        for method, steps in (("chebyshev", base.steps), ("jacobi", a.jacobi_steps)):
            case = dataclasses.replace(base, relaxation=Relaxation(method, tol=a.tol))
            t = time.perf_counter()
            tr = pbd.run(pbd.build_model(case), steps=steps, every=None, progress=False)
            wall = time.perf_counter() - t
            r = tr.relaxation
            n = int(tr.steps[-1])
            if r["value"] is None:
                how = f"{n} steps, none of them after the leaders stopped"
            elif r["stopped"]:
                how = f"{n} steps"
            else:
                rho = spec.rho if method == "jacobi" else spec.rho_centred
                how = f"not within {a.tol:g} after {n} steps (distance {r['value']:.3g}); " \
                      f"~{n + math.log(a.tol / r['value']) / math.log(rho):.0f} steps on the slowest mode"
            print(f"  {method:9s} {how}; {wall:.1f} s")


if __name__ == "__main__":
    main()
