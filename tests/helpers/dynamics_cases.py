"""Case files for the dynamics and accuracy tests: the cap case's machine with a CL file of our own."""
from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
CAP = ROOT / "cases" / "paper-ellipsoid-cap.toml"
WORKPIECE_ORIGIN = np.array([0.0, 0.0, 300.0])
CL0 = np.array([0.0, 0.0, 1100.0 - 727.861])  # SPEC sec. 6 hand value: CL0 z = z_B - 727.861


def write_case(tmp_path: Path, cl_h0, axes=None, *, toolpath_extra: str = "", tables: str = "", name: str = "case.toml") -> Path:
    """A case on the paper machine whose CL file puts CL at ``cl_h0`` (H0, zero table offset)."""
    cl_h0 = np.atleast_2d(np.asarray(cl_h0, float))
    axes = np.tile([0.0, 0.0, 1.0], (len(cl_h0), 1)) if axes is None else np.atleast_2d(np.asarray(axes, float))
    cl_p = cl_h0 - WORKPIECE_ORIGIN
    with open(tmp_path / "cl.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["x", "y", "z", "i", "j", "k"])
        for p, t in zip(cl_p, axes):
            w.writerow([f"{v:.12f}" for v in (*p, *t)])
    text = CAP.read_text()
    head = text[: text.index("[toolpath]")]
    path = tmp_path / name
    path.write_text(head + '[toolpath]\nfile = "cl.csv"\n' + toolpath_extra + "\n" + tables + "\n")
    return path


def read_program(out: Path) -> list[dict]:
    with open(out / "program.csv", newline="") as fh:
        return list(csv.DictReader(fh))
