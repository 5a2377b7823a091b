"""Translation bounds from what the cameras see, for input whose object may cross the whole image.

A scene's translation bounds describe where its synthetic motions go (the hand's +-8 cm); filmed input
goes anywhere the cameras see. :func:`widen_translations_to_view` widens each free joint's translation
DOFs to the part of the world that every camera seeing that direction from the side sees: for a world
axis and a camera whose optical axis is within 30 degrees of perpendicular to it, the positions along the
axis, on the line through the object's default position, that project inside the camera's image (through
the intrinsics; distortion ignored); the other cameras only ask the object to stay in front of them. The
ranges are intersected (the object must stay in view of each) and joined to the scene's bounds, which are
never narrowed. An axis that
no camera sees from the side (the depth of a single camera) keeps the scene's bounds: one view cannot
tell that distance, and a wider range would only let size and distance trade off. A scene names the
translations that follow the view (``"view_bounds"`` in its ``dofs``; default every free-joint
translation): the body's are the floor's two axes, as a person's pelvis stays at its height.
"""

from __future__ import annotations

import numpy as np

from silenv.model.cameras import Camera, CameraRig
from silenv.model.pose_space import PoseSpace

__all__ = ["widen_translations_to_view", "LATERAL_COS"]

# a camera sees an axis from the side when its optical axis is within 30 degrees of perpendicular to it: then
# the direction it looks along has a component of at least 1/sqrt(3) > cos(60 deg) on an axis it does not
# widen, so no single camera lets the object slide along its line of sight
LATERAL_COS = 0.5
_NEAR = 0.01  # metres in front of a camera that a position must be


def _range_along(camera: Camera, axis: np.ndarray, point: np.ndarray) -> tuple[float, float] | None:
    """The positions along the world ``axis``, on the line through ``point``, that ``camera`` sees inside
    its image where it sees the axis from the side, or (where it does not) that are in front of it; None
    where no part of the line is.

    In camera coordinates the line is ``X(t) = X0 + t d``; each image edge (and being in front) is one
    inequality ``a + b t >= 0`` once multiplied by the positive depth, so the part in view is an interval.
    """
    x0, d = camera.R @ point + camera.t, camera.R @ axis
    (fx, fy), (cx, cy) = (camera.fx, camera.fy), (camera.cx, camera.cy)
    # pixel centres at 0 .. width - 1 (OpenCV's convention): the image's outer edges half a pixel beyond
    umin, umax, vmin, vmax = -0.5, camera.width - 0.5, -0.5, camera.height - 0.5
    rows = np.array([[fx, 0.0, cx - umin], [-fx, 0.0, umax - cx], [0.0, fy, cy - vmin], [0.0, -fy, vmax - cy],
                     [0.0, 0.0, 1.0]])
    offsets = np.array([0, 0, 0, 0, _NEAR])
    if not _sees_from_side(camera, axis):
        rows, offsets = rows[4:], offsets[4:]  # only in front: the image edges bound what it sees from the side
    a, b = rows @ x0 - offsets, rows @ d
    lo, hi = -np.inf, np.inf
    for ai, bi in zip(a, b, strict=True):
        if bi > 0:
            lo = max(lo, -ai / bi)
        elif bi < 0:
            hi = min(hi, -ai / bi)
        elif ai < 0:
            return None
    if not lo < hi:
        return None
    start = float(point @ axis)
    return start + lo, start + hi


def _sees_from_side(camera: Camera, axis: np.ndarray) -> bool:
    return abs(float(camera.R[2] @ axis)) <= LATERAL_COS


def widen_translations_to_view(space: PoseSpace, rig: CameraRig) -> dict[str, tuple[float, float]]:
    """Widen ``space``'s free-joint translation bounds to what ``rig`` sees (see the module docstring);
    returns the new bounds of the DOFs that changed, by name (metres)."""
    widened: dict[str, tuple[float, float]] = {}
    follows = set(space.follows_view.tolist())
    for index in space.free_translations:
        point = space.default[index]
        for k, dof in enumerate(index):
            if dof not in follows:
                continue
            axis = np.eye(3)[k]
            ranges = [_range_along(c, axis, point) for c in rig]
            if not any(_sees_from_side(c, axis) for c in rig) or None in ranges:
                continue
            lo = max(r[0] for r in ranges if r is not None)
            hi = min(r[1] for r in ranges if r is not None)
            if lo < hi and space.widen(np.array([dof]), np.array([lo]), np.array([hi])).size:
                widened[space.names[dof]] = (float(space.lower[dof]), float(space.upper[dof]))
    return widened
