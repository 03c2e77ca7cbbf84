"""Files from FEM solutions: VTU (meshio) and a figure; the CLI hook.

Every file is written under a temporary name in the target folder and
renamed into place (`os.replace`), so an interrupted run leaves nothing
half-written under the final name.
"""

from __future__ import annotations

from pathlib import Path

import meshio
import numpy as np

from ..io import atomic_path


def write_vtu(solution, path) -> Path:
    """Write the deformed mesh with point data displacement (Nv, 3),
    strain_energy_density (Nv,) and stress (Nv, 3: xx, yy, xy)."""
    path = Path(path)
    m = solution.mesh
    uv = solution.vertex_displacement()
    pts = np.column_stack([m.p.T + uv, np.zeros(m.nvertices)])
    mesh = meshio.Mesh(
        pts, [("triangle", m.t.T.astype(np.int64))],
        point_data={
            "displacement": np.column_stack([uv, np.zeros(m.nvertices)]),
            "reference": np.column_stack([m.p.T, np.zeros(m.nvertices)]),
            "strain_energy_density": solution.strain_energy_density(),
            "stress": solution.stress_at_nodes(),
        },
    )
    with atomic_path(path) as tmp:
        meshio.write(tmp, mesh, file_format="vtu")
    return path


def write_figure(solution, path) -> Path:
    """Write a PNG of the deformed mesh coloured by |u|."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    from .plots import plot_deformed

    path = Path(path)
    ax = plot_deformed(solution)
    try:
        with atomic_path(path) as tmp:
            ax.figure.savefig(tmp, dpi=150, format="png")
    finally:
        plt.close(ax.figure)
    return path


def cli_run(case, out_dir, *, model=None, nu=None, order=None, h=None, plane=None) -> dict:
    """Solve `case` and write ``fem.vtu`` and ``fem.png`` into `out_dir`.

    None settings come from ``case.fem``. Returns a JSON-ready summary:
    case, model, nu, plane, order, h, n_dofs, strain_energy, reactions
    (name -> [fx, fy]), seconds, load_steps, newton_iterations, files.
    Bad settings raise ValueError before anything is written.
    """
    from ..io import check_output_target, output_directory
    from .problem import _resolve, solve_case

    model, nu, order, h, plane = _resolve(case, model, nu, order, h, plane)
    out = check_output_target(out_dir)
    sol = solve_case(case, model=model, nu=nu, order=order, h=h, plane=plane)
    with output_directory(out) as tmp:
        write_vtu(sol, tmp / "fem.vtu")
        write_figure(sol, tmp / "fem.png")
    files = [str(out / "fem.vtu"), str(out / "fem.png")]
    return {
        "case": case.name,
        "model": model,
        "nu": float(nu),
        "plane": plane,
        "order": int(order),
        "h": float(h),
        "n_dofs": int(sol.n_dofs),
        "strain_energy": float(sol.strain_energy),
        "reactions": {k: [float(v[0]), float(v[1])] for k, v in sol.reactions.items()},
        "seconds": float(sol.seconds),
        "load_steps": len(sol.newton_history),
        "newton_iterations": int(sum(len(r) for r in sol.newton_history)),
        "files": files,
    }
