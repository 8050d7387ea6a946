"""Poses at the steps and between them: the controller's interpolation models.

The program (six leg lengths and three table offsets per step) is what the
machine runs; between two steps the controller interpolates either

``"pose"`` (default, LinuxCNC's way)
    the tool control point CL moves on the straight line between the two CLs
    (in H0), the platform rotation by slerp, the table offsets linearly;
``"legs"``
    the six leg lengths and the table offsets linearly; the pose at each
    instant is the forward kinematics of the interpolated leg lengths, so the
    tool's path bends between steps.

Every between-step check (collision sweep, cut, gouge attribution) samples the
same model through :class:`Motion`, so that they all judge the motion the
machine really makes. The move from step n-1 to step n belongs to step n.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..geometry.rotations import slerp

__all__ = ["PoseSamples", "Motion"]


@dataclass(frozen=True)
class PoseSamples:
    """k platform poses (at steps or in between), all arrays with leading k."""

    platform2machine: np.ndarray  # (k, 3, 3) R: HD -> H0
    platform_origin: np.ndarray  # (k, 3) p in H0, mm
    table_offset: np.ndarray  # (k, 3) (dx, dy, dz), mm
    cl_machine: np.ndarray  # (k, 3) ball centre CL in H0, mm
    cl_workpiece: np.ndarray  # (k, 3) ball centre CL in P, mm
    axis: np.ndarray  # (k, 3) unit tool axis t (tip -> spindle), H0 (= P)

    def __len__(self) -> int:
        return len(self.platform_origin)

    def platform_joints(self, platform_joints_in_platform: np.ndarray) -> np.ndarray:
        """Platform joint centres in H0, (k, 6, 3): ``A_j = p + R a_j``."""
        return self.platform_origin[:, None, :] + np.einsum("kij,lj->kli", self.platform2machine, platform_joints_in_platform)


class Motion:
    """The poses a program produces at its steps and during its moves.

    Parameters
    ----------
    steps : PoseSamples
        The N step poses (as the program produces them).
    ell : float
        Distance from the platform joint plane to CL along the tool axis.
    workpiece_origin : (3,) array
        H0 position of frame P at zero table offset.
    interpolation : "pose" | "legs"
    legs_to_poses : callable, optional
        For ``"legs"``: ``f(leg_lengths (k, 6), seed_index (k,) int) -> (R (k,3,3), p (k,3))``,
        forward kinematics seeded from the step pose ``seed_index``.
    leg_lengths : (N, 6) array, optional
        The program's leg lengths (needed for ``"legs"``).
    """

    def __init__(
        self,
        steps: PoseSamples,
        ell: float,
        workpiece_origin: np.ndarray,
        interpolation: str = "pose",
        legs_to_poses: Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]] | None = None,
        leg_lengths: np.ndarray | None = None,
    ):
        if interpolation not in ("pose", "legs"):
            raise ValueError(f"unknown interpolation {interpolation!r}")
        if interpolation == "legs" and (legs_to_poses is None or leg_lengths is None):
            raise ValueError("'legs' interpolation needs legs_to_poses and leg_lengths")
        self.steps = steps
        self.ell = float(ell)
        self.workpiece_origin = np.asarray(workpiece_origin, float)
        self.interpolation = interpolation
        # public: a copy of the motion (e.g. the scene's with its missing poses filled) is
        # built from these, so they are part of what a Motion is, not its internals
        self.legs_to_poses = legs_to_poses
        self.leg_lengths = leg_lengths

    @property
    def n_steps(self) -> int:
        return len(self.steps)

    def between(self, step: int | np.ndarray, fractions: np.ndarray) -> PoseSamples:
        """Poses during the move into ``step`` (from ``step - 1``) at ``fractions`` in [0, 1].

        ``step`` may be an int (then ``fractions`` is (k,)) or an array (k,) of step
        numbers paired element-wise with ``fractions`` (k,). Step 0 has no move
        into it: its samples are the step-0 pose.
        """
        s = np.asarray(fractions, float)
        i1 = np.broadcast_to(np.asarray(step, int), s.shape).astype(int)
        i0 = np.maximum(i1 - 1, 0)
        st = self.steps
        off = (1 - s)[:, None] * st.table_offset[i0] + s[:, None] * st.table_offset[i1]
        if self.interpolation == "pose":
            cl = (1 - s)[:, None] * st.cl_machine[i0] + s[:, None] * st.cl_machine[i1]
            R = slerp(st.platform2machine[i0], st.platform2machine[i1], s)
            axis = R[..., :, 2]
            p = cl + self.ell * axis
        else:
            L = (1 - s)[:, None] * self.leg_lengths[i0] + s[:, None] * self.leg_lengths[i1]
            R, p = self.legs_to_poses(L, i0)
            axis = R[..., :, 2]
            cl = p - self.ell * axis
        clw = cl - self.workpiece_origin - off
        return PoseSamples(R, p, off, cl, clw, axis)

