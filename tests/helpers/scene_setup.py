"""The paper machine as the scene's arrays, scene geometry from case keys, poses in frame P.

The scene tests state distances in frame P (the part at the origin): ``poses`` turns CL
points in P, an axis and table offsets into the pose samples the scene checks.
"""
from __future__ import annotations

import numpy as np

from psk_verify.geometry.rotations import minimal_rotation_from_z
from psk_verify.geometry.surface import Ellipsoid
from psk_verify.io.casefile import CaseDocument
from psk_verify.kinematics.motion import Motion, PoseSamples
from psk_verify.io.scene_keys import scene_geometry_from_case
from psk_verify.scene.bodies import MachineArrays

ELL = 150.0
Z_B = 1100.0
CL0_Z = Z_B - 727.861
WO = np.array([0.0, 0.0, 300.0])  # frame P in H0
SURF = Ellipsoid((25.0, 50.0, 20.0))
# tool defaults (psk_verify.geometry.tool): flutes 7.5 above CL, shank 7.5..22.5 (r 2.5), holder 22.5..62.5 (r 15)
FLUTE, GAUGE, NOSE = 7.5, 22.5, 62.5


def paper_machine(leg_diameter: float = 30.0) -> MachineArrays:
    a = np.radians([-15, 15, 105, 135, 225, 255])
    B = np.c_[300 * np.cos(a), 300 * np.sin(a), np.full(6, Z_B)]
    a = np.radians([315, 45, 75, 165, 195, 285])
    A = np.c_[200 * np.cos(a), 200 * np.sin(a), np.zeros(6)]
    return MachineArrays(B, A, ELL, (250.0, 950.0), float(leg_diameter), WO)


def geometry(machine=None, extra: dict | None = None, surface=SURF):
    data = {"tool": {"radius": 2.5}, "workpiece": {"stock_allowance": 0.3}}
    for k, v in (extra or {}).items():
        data.setdefault(k, {}).update(v)
    doc = CaseDocument("test.toml", data)
    return scene_geometry_from_case(doc.root(), machine or paper_machine(), surface=surface, case_dir=".")


def poses(cl_p, t=None, off=None) -> PoseSamples:
    """Poses with CL given in frame P (so the part is at the origin), axis t, offsets."""
    cl_p = np.atleast_2d(np.asarray(cl_p, float))
    n = len(cl_p)
    t = np.tile([0.0, 0.0, 1.0], (n, 1)) if t is None else np.broadcast_to(np.asarray(t, float), (n, 3)).copy()
    t = t / np.linalg.norm(t, axis=1)[:, None]
    off = np.zeros((n, 3)) if off is None else np.broadcast_to(np.asarray(off, float), (n, 3)).copy()
    cl = cl_p + WO + off
    R = minimal_rotation_from_z(t)
    return PoseSamples(R, cl + ELL * t, off, cl, cl_p, t)


def motion(st: PoseSamples) -> Motion:
    return Motion(st, ELL, WO, "pose")


ZERO_CL_P = np.array([0.0, 0.0, CL0_Z]) - WO
