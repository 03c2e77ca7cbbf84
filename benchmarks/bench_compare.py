"""Timings of `pbd-vs-fem compare astm_square`, broken down, and the cost of
PBD against FEM at equal accuracy. Prints; asserts nothing.

    python benchmarks/bench_compare.py [--relax-steps N] [--rounds R] [--no-cost] [--against CHECKOUT]
                                       [--stages]

First the user's wait: the whole CLI command in a fresh process (imports
included), cold (mesh cache off) and warm (mesh cache on, second run), the
minimum of R rounds (the machine may be loaded by other work), with the
figures drawn by painters (the default, pbd_vs_fem/painters.py) and in
the command's process (PBD_VS_FEM_PAINTERS=0), alternated, and the
import time alone. `--stages` prints the timeline of one fresh
`compare astm_square`: when each stage of the command's process ends and
when each figure job of the painter starts and ends, with painters and
without.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

# the project's modules are imported where used: --stages times their imports


def _t(f, *a, **k):
    t0 = time.perf_counter()
    out = f(*a, **k)
    return out, time.perf_counter() - t0


def breakdown(case):
    from pbd_vs_fem.comparisons.measures import engines
    from pbd_vs_fem.comparisons.measures.fields import follower_field
    from pbd_vs_fem.comparisons.measures.fit import fit_nu
    from pbd_vs_fem.comparisons.studies.compare import compare_case

    P = engines.pbd()
    print(f"== compare {case.name}: phases (each timed on its own, warm caches where noted)")
    model, t_build = _t(P.build_model, case)
    x, t_eq = _t(P.equilibrium, model)
    print(f"  PBD build_model            {t_build:8.3f} s   ({model.n_sites} sites)")
    print(f"  PBD exact equilibrium      {t_eq:8.3f} s")
    tr, t_run = _t(P.run, model, steps=case.steps, every=max(1, case.steps // 50), progress=False)
    print(f"  PBD relaxation {case.steps} steps {t_run:8.3f} s   ({1e3 * t_run / case.steps:.3f} ms/step)")
    sites = follower_field(model.reference, x, model.kind)
    s = case.fem
    solver, t_setup = _t(engines.fem_linear_solver, case, nu=s.nu, order=s.order, h=s.h, plane=s.plane)
    print(f"  FEM setup (mesh, assembly, factorisation, unit solves) {t_setup:8.3f} s   ({solver.n_dofs} DOFs)")
    d = case.leader_displacements(case.steps)
    sol, t_solve = _t(solver.solve, d)
    print(f"  FEM solve (superposition)  {t_solve:8.4f} s")
    u, t_int = _t(sol.displacement_at, sites.points)
    print(f"  FEM at {len(sites)} sites     {t_int:8.4f} s")
    _, t_nu = _t(engines.fem_linear_solver, case, nu=0.2, order=s.order, h=s.h, plane=s.plane)
    print(f"  FEM new nu (recombine, factorise) {t_nu:8.3f} s")
    # the fit compare runs: the FEM clamped where its comparison clamps it
    from pbd_vs_fem.comparisons.measures.continuum import CLAMP
    from pbd_vs_fem.comparisons.measures.continuum import clamp_case
    from pbd_vs_fem.comparisons.studies.compare import LINEAR_XATOL

    field = engines.FEMField(clamp_case(model, CLAMP), sites.points)
    scale = case.max_leader_displacement()
    field.at(d)  # its mesh and assembly, which compare's first FEM solve builds
    f, t_fit = _t(fit_nu, field.error_function(sites.u, d, scale), xatol=LINEAR_XATOL)
    print(f"  nu fit                     {t_fit:8.3f} s   ({f.evaluations} evaluations, nu_fit = {f.nu:.5f}; "
          f"{t_fit / f.evaluations * 1e3:.0f} ms each)")
    comp, t_all = _t(compare_case, case)
    print(f"  compare_case total         {t_all:8.3f} s")
    from pbd_vs_fem.fast import painters
    from pbd_vs_fem.comparisons.outputs.comparison import compare_case_cli

    t_ws = {}
    for how in (False, True):  # figures drawn here, then by painters (started first, as the CLI does)
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            p = painters.start(warm=("pbd_vs_fem.comparisons.outputs.plots",)) if how else None
            compare_case_cli(case, os.path.join(tmp, "o"), painters=p)
            t_ws[how] = time.perf_counter() - t0
    print(f"  compare_case_cli (comparison, files, figures) {t_ws[False]:8.3f} s drawing here, {t_ws[True]:.3f} s "
          f"with painters (pbd_vs_fem/painters.py)")
    m = comp.metrics
    print(f"  metrics: error_rms {m['error_rms']:.4g}, error_max {m['error_max']:.4g}, nu_gauge pbd {m['nu_gauge_pbd']:.3g} "
          f"fem {m['nu_gauge_fem']:.4g}, nu_fit {m['nu_fit']:.4g}, error at fit {m['error_rms_at_fit']:.4g}, "
          f"PE1/W {m['energy_ratio_mean']:.4g} (spread {m['energy_ratio_spread']:.2g})")
    return comp


def equal_accuracy(case, comp, relax_steps):
    from pbd_vs_fem.comparisons.studies.cost import cost_table, fem_cost, relaxation_cost

    print(f"\n== cost at equal accuracy on {case.name} (each method against its own converged answer)")
    relax = relaxation_cost(case, max_steps=relax_steps, every=250)
    fem = fem_cost(case, comp.sites.points, nu=comp.case.fem.nu,
                   runs=((1, 4.0), (1, 2.0), (1, 1.0), (2, 8.0), (2, 4.0), (2, 2.0), (2, 1.0)), reference_h=0.5)
    print("  FEM runs (cold: mesh, assembly, factorisation, solve, evaluation):")
    for o, h, n, sec, e in zip(fem.order, fem.h, fem.dofs, fem.seconds, fem.error_rms):
        print(f"    P{o} h = {h:<4g} {n:8d} DOFs {sec:8.3f} s   error vs P2 h = {fem.reference_h:g}: {e:.3e}")
    print(f"  PBD: {1e3 * relax.seconds_per_step:.3f} ms/step; exact equilibrium (build + solve) {relax.equilibrium_seconds:.3f} s; "
          f"distance after {int(relax.steps[-1])} steps {relax.distance_rms[-1]:.3e}")
    tols = (1e-1, 1e-2, 1e-3, float(f"{comp.metrics['error_rms_at_fit']:.2g}"))
    print(f"  {'tolerance':>10} {'PBD steps':>10} {'PBD relax s':>12} {'PBD direct s':>13} {'FEM s':>8}  FEM run")
    for r in cost_table(relax, fem, sorted(set(tols), reverse=True)):
        print(f"  {r['tolerance']:10.2g} {r['pbd_relaxation_steps']:10.0f} {r['pbd_relaxation_seconds']:12.3f} "
              f"{r['pbd_equilibrium_seconds']:13.3f} {r['fem_seconds']:8.3f}  {r['fem_run']}")


def _wall(cmd, env) -> float:
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, capture_output=True, env=env)
    return time.perf_counter() - t0


def _cpu_wall(cmd, env, cwd) -> tuple[float, float]:
    """Wall and CPU seconds (user + system, children included) of a command."""
    r0 = os.times()
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, capture_output=True, env=env, cwd=cwd)
    wall = time.perf_counter() - t0
    r1 = os.times()
    return wall, (r1.children_user - r0.children_user) + (r1.children_system - r0.children_system)


def side_by_side(rounds: int, other: str) -> None:
    """This checkout's `compare astm_square` and another's (e.g. the main
    branch's), alternated round by round so that both see the same load:
    minimum wall and CPU seconds of each, and their ratio."""
    root = Path(__file__).resolve().parents[1]
    trees = {"this": str(root), "other": str(Path(other).resolve())}
    res = {k: [] for k in trees}
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(rounds):
            for k, tree in trees.items():
                env = dict(os.environ, PYTHONPATH=tree, PBD_VS_FEM_CACHE=os.path.join(tmp, "cache-" + k))
                cmd = [sys.executable, "-m", "pbd_vs_fem.cli", "compare", "astm_square", "--out", os.path.join(tmp, f"{k}{r}")]
                if r == 0:
                    _cpu_wall(cmd, env, tree)  # fill the mesh cache, warm the disk
                res[k].append(_cpu_wall(cmd, env, tree))
    with open("/proc/loadavg") as f:
        load = f.read().split()[0]
    w = {k: min(x[0] for x in v) for k, v in res.items()}
    c = {k: min(x[1] for x in v) for k, v in res.items()}
    print(f"== compare astm_square side by side, mesh cached (minimum of {rounds} alternated rounds; load average "
          f"{load} at the end on {os.cpu_count()} cores)")
    print(f"  this checkout  {w['this']:6.2f} s wall  {c['this']:6.2f} s CPU")
    print(f"  {other}  {w['other']:6.2f} s wall  {c['other']:6.2f} s CPU")
    print(f"  ratio this / other: wall {w['this'] / w['other']:.2f}, CPU {c['this'] / c['other']:.2f}")


#: What `compare` needs from its dependencies (the PDF backend brings fontTools' subsetter).
LIBRARIES = ("import numpy, scipy.sparse, scipy.sparse.linalg, scipy.spatial, skfem, matplotlib.pyplot, "
             "matplotlib.backends.backend_pdf")


def user_wait(rounds: int) -> None:
    root = Path(__file__).resolve().parents[1]
    env = dict(os.environ, PYTHONPATH=str(root))
    with open("/proc/loadavg") as f:
        load = f.read().split()[0]
    print(f"== the user's wait (minimum of {rounds} rounds; load average {load} on {os.cpu_count()} cores)")
    imp = min(_wall([sys.executable, "-c", "import pbd_vs_fem.cli"], env) for _ in range(rounds))
    full = min(_wall([sys.executable, "-c", "import pbd_vs_fem.comparisons.studies.compare, pbd_vs_fem.comparisons.outputs.plots"], env)
               for _ in range(rounds))
    print(f"  import pbd_vs_fem.cli {imp:.2f} s; with the comparison and plotting modules {full:.2f} s")
    # the floor of any compare on this stack: the libraries it needs, imported by a bare interpreter
    bare = min(_wall([sys.executable, "-c", "pass"], env) for _ in range(rounds))
    libs = min(_wall([sys.executable, "-c", LIBRARIES], env) for _ in range(rounds))
    print(f"  the interpreter alone {bare:.2f} s; importing the libraries compare uses ({LIBRARIES[7:]}) {libs:.2f} s")
    with tempfile.TemporaryDirectory() as tmp:
        cli = [sys.executable, "-m", "pbd_vs_fem.cli", "compare", "astm_square", "--out", os.path.join(tmp, "o")]
        cold = min(_wall(cli, dict(env, PBD_VS_FEM_CACHE="off")) for _ in range(rounds))
        cache = dict(env, PBD_VS_FEM_CACHE=os.path.join(tmp, "cache"))
        _wall(cli, cache)
        warm, here = [], []
        for _ in range(rounds):  # alternated: the same load for both
            warm.append(_wall(cli, cache))
            here.append(_wall(cli, dict(cache, PBD_VS_FEM_PAINTERS="0")))
    print(f"  pbd-vs-fem compare astm_square: {cold:.2f} s cold (no mesh cache), {min(warm):.2f} s with the mesh "
          f"cached; drawing in the command's process (PBD_VS_FEM_PAINTERS=0) {min(here):.2f} s")


def _stages_child(out: str, use_painters: bool) -> None:
    """Run `pbd-vs-fem compare astm_square` in this fresh process as the
    command line does, and print a timeline: seconds since the process
    started at which each stage of this process ends and each figure job
    of the painter starts and ends (wall seconds on both sides)."""
    t_start = time.perf_counter()
    events: list[tuple[float, str, str]] = []

    def at(who, what):
        events.append((time.perf_counter() - t_start, who, what))

    from pbd_vs_fem import cli
    from pbd_vs_fem.cli import compare as cli_compare
    from pbd_vs_fem.fast import painters

    at("command", "imports of the command line")
    os.environ[painters.ENV] = "1" if use_painters else "0"  # painters whatever the load, or none
    real_warm, real_draw, real_submit, real_finish = (painters._warm_up, painters._draw_job,
                                                      painters.Painters.submit, painters.Painters.finish)

    def report(who, what):  # from the painter's processes: through a pipe (stdout is this process's)
        os.write(pipe_w, f"{time.perf_counter() - t_start:.4f}|{who}|{what}\n".encode())

    def warm(modules):
        report("painter", "warm-up starts")
        real_warm(modules)
        report("painter", "warm-up done (matplotlib, fonts)")

    def draw(job, fd):
        report("painter", f"  {job[3].name} starts")
        real_draw(job, fd)
        report("painter", f"  {job[3].name} written")

    def submit(self, draw_, data, path, **kw):
        at("command", f"  sends {Path(path).name}")
        return real_submit(self, draw_, data, path, **kw)

    def finish(self):
        at("command", "waits for the figures")
        r = real_finish(self)
        at("command", "figures done")
        return r

    pipe_r, pipe_w = os.pipe()
    painters._warm_up, painters._draw_job = warm, draw
    painters.Painters.submit, painters.Painters.finish = submit, finish
    def wrap(mod_name, name, label):
        import importlib

        mod = importlib.import_module(mod_name)
        f = getattr(mod, name)

        def g(*a, **k):
            try:
                return f(*a, **k)
            finally:
                at("command", label)

        setattr(mod, name, g)

    real_load = cli_compare.load_case

    def load(*a, **k):
        r = real_load(*a, **k)
        at("command", "case loaded (casefile, engines and their imports)")
        # the stages wrapped once their modules are loaded, as the command loads them
        wrap("pbd_vs_fem.comparisons.studies.compare", "solve_both", "  PBD model, equilibrium, relaxation; FEM field")
        wrap("pbd_vs_fem.comparisons.studies.compare", "_lag_history", "  lag curve")
        wrap("pbd_vs_fem.comparisons.studies.compare", "_fit", "  nu fit")
        wrap("pbd_vs_fem.comparisons.studies.compare", "_energy_history", "  energy scale")
        wrap("pbd_vs_fem.comparisons.studies.compare", "error_split", "  continuum error split")
        wrap("pbd_vs_fem.comparisons.outputs.comparison", "compare_case", "compare_case done")
        at("command", "comparison modules imported")
        return r

    cli_compare.load_case = load
    with contextlib.redirect_stdout(io.StringIO()):
        cli.main(["compare", "astm_square", "--out", out])
    at("command", "end")
    os.close(pipe_w)
    text = b""
    while chunk := os.read(pipe_r, 1 << 16):
        text += chunk
    for line in text.decode().splitlines():
        t, who, what = line.split("|")
        events.append((float(t), who, what))
    for t, who, what in sorted(events):
        print(f"  {t:6.3f} s  {who:8s} {what}")


def stages(rounds: int) -> None:
    """`_stages_child` in fresh processes, with painters and without,
    alternated; the round that ends first of each is printed."""
    root = Path(__file__).resolve().parents[1]
    env = dict(os.environ, PYTHONPATH=str(root))
    best = {}
    with tempfile.TemporaryDirectory() as tmp:
        env["PBD_VS_FEM_CACHE"] = os.path.join(tmp, "cache")
        for r in range(rounds + 1):  # the first round fills the mesh cache
            for par in (False, True):
                cmd = [sys.executable, __file__, "--stages-child", os.path.join(tmp, f"o{r}{par}"), str(int(par))]
                text = subprocess.run(cmd, check=True, capture_output=True, text=True, env=env).stdout
                total = float([ln for ln in text.splitlines() if ln.rstrip().endswith("end")][-1].split()[0])
                if r and (par not in best or total < best[par][0]):
                    best[par] = (total, text)
    with open("/proc/loadavg") as f:
        load = f.read().split()[0]
    for par in (False, True):
        how = "figures drawn by painters (the default)" if par else "figures drawn in the command's process"
        print(f"== compare astm_square timeline, {how} (mesh cached; the fastest of {rounds}; load average {load} "
              f"on {os.cpu_count()} cores)")
        print(best[par][1], end="")


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--relax-steps", type=int, default=100_000, help="relaxation steps for the equal-accuracy table")
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--no-cost", action="store_true", help="skip the equal-accuracy table")
    p.add_argument("--against", metavar="CHECKOUT", help="also time another checkout's CLI (e.g. the main branch's), "
                   "alternated with this one's, and print the ratio")
    p.add_argument("--stages", action="store_true", help="print the wall time of each stage and stop")
    p.add_argument("--stages-child", nargs=2, metavar=("OUT", "PARALLEL"), help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.stages_child:
        _stages_child(args.stages_child[0], args.stages_child[1] == "1")
        return
    if args.stages:
        stages(args.rounds)
        return
    if args.against:
        side_by_side(args.rounds, args.against)
    user_wait(args.rounds)
    from pbd_vs_fem.catalogue import get_case

    case = get_case("astm_square")
    comp = breakdown(case)
    if not args.no_cost:
        equal_accuracy(case, comp, args.relax_steps)


if __name__ == "__main__":
    main()
