"""Time `pbd-vs-fem reproduce` for the whole catalogue under every reading
set (and the ASTM pair search), with progress, on the given number of
worker processes; print its wall and CPU time (worker processes included),
the machine's load and the verdict counts per reading.

    python benchmarks/bench_reproduce.py [--jobs 2] [--out DIR] [--no-thumbnails]
"""

import argparse
import os
import tempfile

from pbd_vs_fem.comparisons.outputs.reproduction_command import reproduce_to


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--out", default=None)
    p.add_argument("--no-thumbnails", action="store_true")
    a = p.parse_args()
    out = a.out or tempfile.mkdtemp(prefix="reproduce-")
    res = reproduce_to(out, jobs=a.jobs, progress=True, thumbnails=not a.no_thumbnails)
    load = os.getloadavg()
    print(f"reproduce: {len(res.cases)} cases x {len(res.readings)} readings, {res.n_runs} runs + "
          f"{2 * len(res.pair)} ASTM-pair runs, {res.seconds:.1f} s wall on {a.jobs} workers, "
          f"{res.cpu_seconds:.1f} s CPU in all (load average {load[0]:.1f} {load[1]:.1f} {load[2]:.1f} "
          f"on {os.cpu_count()} cores)")
    for r, _ in res.readings:
        c = res.counts(r)
        print(f"  {r}: {c['reproduced']} reproduced, {c['partly']} partly, {c['not']} not, "
              f"{c['premise failed']} premise failed")
    print(f"  best reading: {res.best_reading()}; wrote {out}")


if __name__ == "__main__":
    main()
