"""`pbd-vs-fem fem`: a case solved with finite elements alone."""

from __future__ import annotations

import contextlib

from ..io import claim_output, stage
from .common import (KEPT_ON_INTERRUPT, add_fem_options, coarse_mesh_note, describe, load_case, out_dir, with_fem_options,
                     work)


@contextlib.contextmanager
def fem_trouble(case):
    """An FEM solve that cannot reach the load is an error naming the case,
    how far it got and what to change -- not a traceback."""
    load_error = work().fem.LoadError
    try:
        yield
    except load_error as e:
        raise ValueError(
            f"case {case.name!r}: {e}; accepted: a smaller leader displacement, a finer mesh (--h) "
            "or --model linear"
        ) from None


def add_parser(sub) -> None:
    f = sub.add_parser("fem", help="solve a case with finite elements", **describe(
        "Solve a case's shape under its leaders' final displacement with scikit-fem (linear or neo-Hookean, "
        "plane stress or strain, P1 or P2 on a body-fitted mesh) and print the DOFs, the strain energy at E = 1 "
        "and the reaction on each leader region.",
        "pbd-vs-fem fem astm_square --out out/fem --model neo-hookean --order 2",
        "DIR/fem.vtu            the displacement field for ParaView\n"
        "DIR/fem.png, fem.pdf   the deformed mesh\n" + KEPT_ON_INTERRUPT))
    f.add_argument("case", help="a catalogue name (pbd-vs-fem cases) or a .toml case file")
    f.add_argument("--out", required=True, type=out_dir, metavar="DIR", help="output directory")
    add_fem_options(f)
    f.set_defaults(func=command)


def command(args) -> int:
    cli_run = work().fem.cli_run
    case = with_fem_options(load_case(args.case), args)
    with claim_output(args.out), fem_trouble(case):  # the lock before the solve
        stage(f"meshing and solving {case.name}: {case.fem.model} FEM, P{case.fem.order}, h = {case.fem.h:g}")
        summary = cli_run(case, args.out)
    print(f"{case.name}: {case.fem.model} FEM, {summary['n_dofs']} DOFs, strain energy {summary['strain_energy']:.6g} "
          f"(E = 1), {summary['seconds']:.2f} s")
    for name, force in summary["reactions"].items():
        print(f"  reaction on {name}: ({force[0]:.6g}, {force[1]:.6g})")
    print(f"  wrote {', '.join(str(f) for f in summary['files'])}")
    note = coarse_mesh_note(case)
    if note is not None:
        print(f"  {note}")
    return 0
