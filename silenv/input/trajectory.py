"""A scene's DOF trajectory converted from a recording of real motion (BVH: :mod:`silenv.input.mocap`; Leap
Motion: :mod:`silenv.input.leap`)."""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from silenv.core.exceptions import SilenvWarning
from silenv.model.pose_space import PoseSpace

__all__ = ["MotionTrajectory"]


@dataclass(frozen=True)
class MotionTrajectory:
    """A scene's DOF trajectory converted from a recording of real motion (BVH or Leap Motion).

    ``poses`` ``(frames, n_dof)`` float64, inside the scene's bounds (radians and metres), sampled at ``fps``
    frames per second; ``source`` the recording's path; ``clipped`` ``(n_dof,)`` the fraction of frames in
    which a DOF's converted value lay outside its bounds and was clipped to them.
    """

    poses: np.ndarray
    fps: float
    source: str
    clipped: np.ndarray

    @classmethod
    def within(cls, space: PoseSpace, poses: np.ndarray, fps: float, source: str) -> MotionTrajectory:
        """``poses`` clipped to ``space``'s bounds, the share of frames clipped per DOF kept and warned about."""
        outside = (poses < space.lower - 1e-9) | (poses > space.upper + 1e-9)
        clipped = outside.mean(axis=0)
        if np.any(clipped > 0):
            listed = ", ".join(f"{space.names[i]} {clipped[i]:.1%}" for i in np.flatnonzero(clipped))
            warnings.warn(f"{source}: values beyond the scene's bounds were clipped in this share of frames: "
                          f"{listed} (MotionTrajectory.clipped holds the fractions)", SilenvWarning, stacklevel=3)
        return cls(poses=space.clip(poses), fps=float(fps), source=source, clipped=clipped)
