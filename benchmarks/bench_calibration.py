"""Time the full calibration sweep (every lattice x neighbourhood x rule x
load, roller-grip angles 0, 30, 45 and 90 degrees to the lattice, spacings
a and a/2 for the roller ν and for ν_fit, rigid-rotation columns).

    PYTHONPATH=. python benchmarks/bench_calibration.py OUT [--jobs 2]

Resumable: run it again on the same OUT and only missing configurations
are computed. Prints the wall time and the row count.
"""

import argparse
import time

from pbd_vs_fem.comparisons.studies.calibration import calibrate


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("out")
    ap.add_argument("--jobs", type=int, default=2)
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    res = calibrate(args.out, jobs=args.jobs, progress=True)
    print(f"{len(res.rows)} rows, {res.computed} configurations computed, {res.skipped} resumed, "
          f"{time.perf_counter() - t0:.0f} s on {args.jobs} workers")


if __name__ == "__main__":
    main()
