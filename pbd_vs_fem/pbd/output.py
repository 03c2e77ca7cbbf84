"""Writing a run: the `pbd.npz` contract, paper-like figures, a VTU series.

Every file is written under a temporary name in its final directory and
moved into place with `os.replace`, so a reader never sees half a file.
"""

from __future__ import annotations

import json
from pathlib import Path

import meshio
import numpy as np

from ..io import atomic_path, stage, write_text
from . import plots
from .engine import Trajectory
from .model import PBDModel

#: A VTU series of at least this many points in all (steps x sites) is
#: announced (`io.stage`): about 2 s of writing (0.17-0.27 million points
#: a second, 4 files of 5 x 10^4 and 2 x 10^5 sites, load 7-8).
PROGRESS_POINTS = 500_000


def write_npz(model: PBDModel, traj: Trajectory, path, partial: str | None = None) -> Path:
    """Write the contract arrays: `reference` (N, 2), `kind` (N,) int
    (0 leader, 1 follower, 2 frame), `steps` (S,), `positions` (S, N, 2),
    `pe1`, `pe2` (S, N); plus `broken` (S,), `leader_region` (N,),
    `partial` (a bool: whether the run stopped before its end; with
    `partial` given, its words, also `partial_reason` and `stopped_at`,
    the last step kept) and, where the run reports its relaxation,
    `relaxation`: a JSON string (`chebyshev.Relaxer.report`: the method,
    the spectrum, the stopping measure and its value)."""
    path = Path(path)
    mark = {"partial": np.array(partial is not None)}
    if partial is not None:
        mark.update(partial_reason=np.array(partial), stopped_at=np.array(int(traj.steps[-1]), dtype=np.int64))
    if traj.relaxation is not None:
        mark["relaxation"] = np.array(json.dumps(traj.relaxation))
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
            **mark,
        )
    return path


def write_vtu_series(model: PBDModel, traj: Trajectory, out_dir, name: str = "pbd",
                     partial: str | None = None) -> list[Path]:
    """One `.vtu` per saved step and a `.pvd` collection whose times are the
    step numbers, in ParaView's conventions: points are the reference
    positions and `displacement` (N, 3) is point data, so Warp By Vector on
    it draws the deformed configuration. Vertex cells; point data also
    `kind` (0 leader, 1 follower, 2 frame), `site_id` (the paper's 1-based
    site number for body sites, frame sites numbered after them),
    `leader_region` (-1 for non-leaders), `PE1`, `PE2`. A partial run
    (`partial`: why it stopped) says so in a comment of the `.pvd`.
    A series of `PROGRESS_POINTS` points or more is announced (`io.stage`)."""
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
    if len(traj.steps) * N >= PROGRESS_POINTS:
        stage(f"writing {len(traj.steps)} VTU files of {N:,} points")  # (`out_dir` may be a hidden staging directory)
    for i, t in enumerate(traj.steps):
        u = np.column_stack([traj.positions[i] - model.reference, np.zeros(N)])
        mesh = meshio.Mesh(pts, cells, point_data={**fixed, "displacement": u, "PE1": traj.pe1[i], "PE2": traj.pe2[i]})
        fname = vdir / f"{name}_{int(t):06d}.vtu"
        with atomic_path(fname) as tmp:
            meshio.write(tmp, mesh, file_format="vtu")
        files.append(fname)
        entries.append(f'    <DataSet timestep="{int(t)}" part="0" file="{vdir.name}/{fname.name}"/>')
    pvd = out_dir / f"{name}.pvd"
    note = "" if partial is None else f"<!-- partial: {_comment(partial)}; last step kept {int(traj.steps[-1])} -->\n"
    text = (
        '<?xml version="1.0"?>\n' + note +
        '<VTKFile type="Collection" version="0.1" byte_order="LittleEndian">\n'
        "  <Collection>\n" + "\n".join(entries) + "\n  </Collection>\n</VTKFile>\n"
    )
    write_text(pvd, text)
    files.append(pvd)
    return files


def _comment(text: str) -> str:
    """`text` fit for an XML comment (no ``--`` inside)."""
    while "--" in text:
        text = text.replace("--", "- -")
    return text.rstrip("-")


def write_run(model: PBDModel, trajectory: Trajectory, out_dir, figures: bool = True, vtu: bool = True,
              partial: str | None = None) -> list[Path]:
    """Write `pbd.npz`, the paper-like figures and the VTU series into
    `out_dir` (created if missing). `partial` (why the run stopped before
    its end) marks the npz and the .pvd. Returns the files written."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    files = [write_npz(model, trajectory, out_dir / "pbd.npz", partial)]
    if figures:
        files += plots.write_figures(model, trajectory, out_dir)
    if vtu:
        files += write_vtu_series(model, trajectory, out_dir, partial=partial)
    return files
