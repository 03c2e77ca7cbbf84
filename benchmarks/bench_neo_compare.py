"""`pbd-vs-fem compare CASE --model neo-hookean` against the linear
`compare CASE`, each in a fresh process, alternated. Prints; asserts
nothing.

    python benchmarks/bench_neo_compare.py [--case astm_square] [--rounds R]

Per round: the wall time and the CPU time of the command (its process and
children: the figures' painters included) for each model, and the load
average beside them; then the median of the per-round ratios
neo-Hookean / linear. The machine may be loaded by other work: the ratio
of two commands run side by side is what to read, not either time.
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time


def _run(case: str, model: str, out: str) -> tuple[float, float]:
    """(wall, CPU) seconds of one `compare` command in a fresh process."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "pbd_vs_fem.cli", "compare", case, "--model", model, "--out", out],
                   check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--case", default="astm_square")
    p.add_argument("--rounds", type=int, default=2)
    args = p.parse_args(argv)
    ratios_wall, ratios_cpu = [], []
    with tempfile.TemporaryDirectory() as tmp:
        _run(args.case, "linear", os.path.join(tmp, "warm"))  # the mesh cache filled, as a user's second run
        for r in range(args.rounds):
            got = {}
            for model in ("linear", "neo-hookean"):
                got[model] = _run(args.case, model, os.path.join(tmp, f"{model}{r}"))
                print(f"round {r + 1}: {model:12s} wall {got[model][0]:6.1f} s  CPU {got[model][1]:6.1f} s  "
                      f"load {os.getloadavg()[0]:.1f}", flush=True)
            ratios_wall.append(got["neo-hookean"][0] / got["linear"][0])
            ratios_cpu.append(got["neo-hookean"][1] / got["linear"][1])
    print(f"neo-Hookean / linear, median of {args.rounds} rounds: wall {statistics.median(ratios_wall):.2f}x, "
          f"CPU {statistics.median(ratios_cpu):.2f}x")
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
