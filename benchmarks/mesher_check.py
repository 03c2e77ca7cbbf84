"""Do the regression baselines move with the mesher by more than the
discretisation error? Prints, per baseline case and number, the value on
mesher A's and mesher B's mesh at the case's h and at h/2, and the
difference A - B at h beside the discretisation error estimate
|value(h) - value(h/2)| of each mesher. Default A = triangle (the placed
points), B = triangle-refine (Triangle's quality refinement, the default
before); --b gmsh needs gmsh (pip install .[gmsh]). --b-rev REV takes B
from the package as committed at REV (a change of the mesher itself:
--b triangle --b-rev <the commit before it>).

    python benchmarks/mesher_check.py [--a triangle] [--b triangle-refine] [--b-rev REV]
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

from pbd_vs_fem.comparisons.outputs.baselines import BASELINE_CASES, KEYS, TOLERANCES

CHILD = r"""
import json, sys
import pbd_vs_fem
from dataclasses import replace
from pbd_vs_fem.catalogue import get_case
from pbd_vs_fem.comparisons.studies.compare import compare_case
out = {}
for name in sys.argv[2:]:
    c = get_case(name)
    c = replace(c, fem=replace(c.fem, h=float(sys.argv[1]) * c.fem.h))
    m = compare_case(c, lag=False).metrics
    out[name] = {k: m.get(k) for k in %r}
out["package"] = pbd_vs_fem.__file__
print(json.dumps(out))
""" % (KEYS,)


def package_at(rev: str) -> str:
    """A directory holding `pbd_vs_fem` as committed at `rev` (extracted once)."""
    import io
    import tarfile
    import tempfile
    from pathlib import Path

    root = Path(tempfile.gettempdir()) / f"pbd_vs_fem_mesher_check_{rev}"
    if not (root / "pbd_vs_fem").exists():
        blob = subprocess.run(["git", "-C", str(Path(__file__).resolve().parents[1]), "archive", rev, "pbd_vs_fem"],
                              capture_output=True, check=True).stdout
        with tarfile.open(fileobj=io.BytesIO(blob)) as tar:
            tar.extractall(root, filter="data")
    return str(root)


def run(mesher: str, factor: float, path: str | None = None) -> dict:
    env = dict(os.environ, PBD_VS_FEM_MESHER=mesher, PBD_VS_FEM_CACHE="off")
    if path is not None:  # run there: `python -c` puts the working directory first on the path
        env["PYTHONPATH"] = path
    r = subprocess.run([sys.executable, "-c", CHILD, str(factor), *BASELINE_CASES], env=env, cwd=path,
                       capture_output=True, text=True, check=True)
    return json.loads(r.stdout.strip().splitlines()[-1])


def main() -> None:
    import argparse

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--a", default="triangle")
    ap.add_argument("--b", default="triangle-refine")
    ap.add_argument("--b-rev", default=None, help="B from the package at this commit")
    a = ap.parse_args()
    A, B = a.a, a.b + (f"@{a.b_rev}" if a.b_rev else "")
    path = package_at(a.b_rev) if a.b_rev else None
    res = {(m, f): run(m.split("@")[0], f, path if m == B and path else None) for m in (A, B) for f in (1.0, 0.5)}
    print(f"A = {A} ({res[(A, 1.0)].pop('package')}), B = {B} ({res[(B, 1.0)].pop('package')}).")
    print("The change of mesher moves a number by no more than the discretisation error")
    print("when the difference A-B at h is at most what halving h moves either mesher's value")
    print("(max |X(h)-X(h/2)|), or shrinks under refinement at least like h (|A-B| at h/2 <= |A-B| at h / 2),")
    print("or is within the baseline's own tolerance (round-off; for nu_fit the search's precision)")
    print(f"{'case.key':44s} {'A at h':>12s} {'B at h':>12s} {'A-B at h':>10s} {'A-B at h/2':>10s} "
          f"{'|A(h)-A(h/2)|':>13s} {'|B(h)-B(h/2)|':>13s}  discretisation")
    bad = 0
    for case in BASELINE_CASES:
        for k in KEYS:
            v = {mf: r[case][k] for mf, r in res.items()}
            if any(x is None for x in v.values()):
                continue
            t, g = v[(A, 1.0)], v[(B, 1.0)]
            d1, d2 = t - g, v[(A, 0.5)] - v[(B, 0.5)]
            rel, ab = TOLERANCES[k]
            move = max(abs(t - v[(A, 0.5)]), abs(g - v[(B, 0.5)]))
            ok = abs(d1) <= move or abs(d2) <= 0.5 * abs(d1) or abs(d1) <= max(rel * abs(g), ab)
            bad += not ok
            print(f"{case + '.' + k:44s} {t:12.8f} {g:12.8f} {d1:10.2e} {d2:10.2e} {abs(t - v[(A, 0.5)]):13.2e} "
                  f"{abs(g - v[(B, 0.5)]):13.2e}  {'yes' if ok else 'NO'}")
    print(f"{bad} number(s) not explained by the discretisation")


if __name__ == "__main__":
    main()
