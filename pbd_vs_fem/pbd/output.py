"""Writing a run: the `pbd.npz` contract, paper-like figures, a VTU series.

Every file is written under a temporary name in its final directory and
moved into place with `os.replace`, so a reader never sees half a file.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..io import atomic_path, write_text
from . import plots
from .engine import Trajectory
from .model import PBDModel


def write_npz(model: PBDModel, traj: Trajectory, path) -> Path:
    """Write the contract arrays: `reference` (N, 2), `kind` (N,) int
    (0 leader, 1 follower, 2 frame), `steps` (S,), `positions` (S, N, 2),
    `pe1`, `pe2` (S, N); plus `broken` (S,) and `leader_region` (N,)."""
    path = Path(path)
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        np.savez(
            f,
            reference=np.asarray(model.reference, dtype=np.float64),
            kind=np.asarray(model.kind, dtype=np.int64),
            steps=np.asarray(traj.steps, dtype=np.int64),
            positions=np.asarray(traj.positions, dtype=np.float64),
            pe1=np.asarray(traj.pe1, dtype=np.float64),
            pe2=np.asarray(traj.pe2, dtype=np.float64),
            broken=np.asarray(traj.broken, dtype=np.int64),
            leader_region=np.asarray(model.leader_region, dtype=np.int64),
        )
    return path


def write_vtu_series(model: PBDModel, traj: Trajectory, out_dir, name: str = "pbd") -> list[Path]:
    """One `.vtu` per saved step and a `.pvd` collection whose times are the
    step numbers, in ParaView's conventions: points are the reference
    positions and `displacement` (N, 3) is point data, so Warp By Vector on
    it draws the deformed configuration. Vertex cells; point data also
    `kind` (0 leader, 1 follower, 2 frame), `site_id` (the paper's 1-based
    site number for body sites, frame sites numbered after them),
    `leader_region` (-1 for non-leaders), `PE1`, `PE2`."""
    import meshio  # lazy: meshio's start-up (~60 ms), paid only by a run that writes VTU

    out_dir = Path(out_dir)
    vdir = out_dir / f"{name}_vtu"
    vdir.mkdir(parents=True, exist_ok=True)
    N = model.n_sites
    cells = [("vertex", np.arange(N, dtype=np.int64).reshape(-1, 1))]
    pts = np.column_stack([model.reference, np.zeros(N)])
    fixed = {
        "kind": np.asarray(model.kind, dtype=np.int32),
        "site_id": np.arange(1, N + 1, dtype=np.int64),
        "leader_region": np.asarray(model.leader_region, dtype=np.int32),
    }
    files = []
    entries = []
    for i, t in enumerate(traj.steps):
        u = np.column_stack([traj.positions[i] - model.reference, np.zeros(N)])
        mesh = meshio.Mesh(pts, cells, point_data={**fixed, "displacement": u, "PE1": traj.pe1[i], "PE2": traj.pe2[i]})
        fname = vdir / f"{name}_{int(t):06d}.vtu"
        with atomic_path(fname) as tmp:
            meshio.write(tmp, mesh, file_format="vtu")
        files.append(fname)
        entries.append(f'    <DataSet timestep="{int(t)}" part="0" file="{vdir.name}/{fname.name}"/>')
    pvd = out_dir / f"{name}.pvd"
    text = (
        '<?xml version="1.0"?>\n'
        '<VTKFile type="Collection" version="0.1" byte_order="LittleEndian">\n'
        "  <Collection>\n" + "\n".join(entries) + "\n  </Collection>\n</VTKFile>\n"
    )
    write_text(pvd, text)
    files.append(pvd)
    return files


def write_run(model: PBDModel, trajectory: Trajectory, out_dir, figures: bool = True, vtu: bool = True) -> list[Path]:
    """Write `pbd.npz`, the paper-like figures and the VTU series into
    `out_dir` (created if missing). Returns the files written."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    files = [write_npz(model, trajectory, out_dir / "pbd.npz")]
    if figures:
        files += plots.write_figures(model, trajectory, out_dir)
    if vtu:
        files += write_vtu_series(model, trajectory, out_dir)
    return files
