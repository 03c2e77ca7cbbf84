"""Files from FEM solutions: VTU (meshio) and a figure; the CLI hook.

Every file is written under a temporary name in the target folder and
renamed into place (`os.replace`), so an interrupted run leaves nothing
half-written under the final name.
"""

from __future__ import annotations

from pathlib import Path

import meshio
import numpy as np

from ..figures import save
from ..io import atomic_path, check_output_target, output_directory
from .plots import plot_deformed
from .problem import solve_case


def write_vtu(solution, path) -> Path:
    """Write the mesh in ParaView's conventions: points are the reference
    configuration and `displacement` (Nv, 3) is point data, so Warp By
    Vector on it draws the deformed state. Point data also holds
    `strain_energy_density` (Nv,), the named stress components
    `stress_xx`, `stress_yy`, `stress_xy`, `stress_zz` (0 in plane stress;
    ν(σxx + σyy) for linear plane strain; NaN where the model gives none)
    and `stress`, the same as a 3 x 3 tensor (Nv, 9) that ParaView shows as
    one tensor array."""
    path = Path(path)
    m = solution.mesh
    uv = solution.vertex_displacement()
    n = m.nvertices
    pts = np.column_stack([m.p.T, np.zeros(n)])
    s = np.asarray(solution.stress_at_nodes(), dtype=float)
    sxx, syy, sxy = s[:, 0], s[:, 1], s[:, 2]
    if solution.plane == "stress":
        szz = np.zeros(n)
    elif solution.model == "linear":
        szz = solution.nu * (sxx + syy)
    else:
        szz = np.full(n, np.nan)
    z = np.zeros(n)
    tensor = np.column_stack([sxx, sxy, z, sxy, syy, z, z, z, szz])
    mesh = meshio.Mesh(
        pts, [("triangle", m.t.T.astype(np.int64))],
        point_data={
            "displacement": np.column_stack([uv, np.zeros(n)]),
            "strain_energy_density": solution.strain_energy_density(),
            "stress_xx": sxx, "stress_yy": syy, "stress_xy": sxy, "stress_zz": szz,
            "stress": tensor,
        },
    )
    with atomic_path(path) as tmp:
        meshio.write(tmp, mesh, file_format="vtu")
    return path


def write_figure(solution, path) -> Path:
    """Write a PNG (and a PDF beside it) of the deformed mesh coloured by |u|."""
    ax = plot_deformed(solution)
    return save(ax.figure, Path(path))


def cli_run(case, out_dir) -> dict:
    """Solve `case` at its settings (`case.fem`) and write ``fem.vtu`` and
    ``fem.png`` into `out_dir`.

    Returns a JSON-ready summary: case, model, nu, plane, order, h, n_dofs,
    strain_energy, reactions (name -> [fx, fy]), seconds, load_steps,
    newton_iterations, files. A bad output target raises ValueError before
    anything is solved or written.
    """
    fem = case.fem
    out = check_output_target(out_dir)
    sol = solve_case(case)
    with output_directory(out) as tmp:
        write_vtu(sol, tmp / "fem.vtu")
        write_figure(sol, tmp / "fem.png")
    files = [str(out / "fem.vtu"), str(out / "fem.png"), str(out / "fem.pdf")]
    return {
        "case": case.name,
        "model": fem.model,
        "nu": float(fem.nu),
        "plane": fem.plane,
        "order": int(fem.order),
        "h": float(fem.h),
        "n_dofs": int(sol.n_dofs),
        "strain_energy": float(sol.strain_energy),
        "reactions": {k: [float(v[0]), float(v[1])] for k, v in sol.reactions.items()},
        "seconds": float(sol.seconds),
        "load_steps": len(sol.newton_history),
        "newton_iterations": int(sum(len(r) for r in sol.newton_history)),
        "files": files,
    }
