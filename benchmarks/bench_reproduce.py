"""Time `pbd-vs-fem reproduce` for the whole catalogue under every reading
set (and the ASTM pair search), with progress, on the given number of
worker processes; print the verdict counts per reading.

    python benchmarks/bench_reproduce.py [--jobs 2] [--out DIR]
"""

import argparse
import os
import resource
import tempfile
import time

from pbd_vs_fem.comparisons.reproduction import reproduce


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--out", default=None)
    a = p.parse_args()
    out = a.out or tempfile.mkdtemp(prefix="reproduce-")
    t0 = time.perf_counter()
    res = reproduce(out, jobs=a.jobs, progress=True)
    wall = time.perf_counter() - t0
    load = os.getloadavg()
    cpu = sum(getattr(resource.getrusage(w), f) for w in (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN)
              for f in ("ru_utime", "ru_stime"))
    print(f"reproduce: {len(res.cases)} cases x {len(res.readings)} readings, {res.n_runs} runs + "
          f"{2 * len(res.pair)} ASTM-pair runs, {wall:.1f} s wall on {a.jobs} workers "
          f"(load average {load[0]:.1f} {load[1]:.1f} {load[2]:.1f} on {os.cpu_count()} cores); "
          f"{cpu:.1f} s CPU in all")
    for r, _ in res.readings:
        c = res.counts(r)
        print(f"  {r}: {c['reproduced']} reproduced, {c['partly']} partly, {c['not']} not")
    print(f"  best reading: {res.best_reading()}; wrote {out}")


if __name__ == "__main__":
    main()
