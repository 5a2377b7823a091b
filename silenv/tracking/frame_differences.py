"""Frame differences: spend no budget on DOFs whose parts lie only where the input did not change.

The paper's perspective on using time: between two frames most of the image stays as it was, and a DOF
that only moves parts seen in such still regions has no reason to have changed. :class:`FrameDifferences`
is a :class:`~silenv.tracking.loop.FrameHook` that, each frame:

1. takes the input silhouettes' XOR with the previous frame's, per camera, drops changed pixels with no
   changed 8-neighbour (segmentation noise flickers single pixels; a moving edge changes a connected strip,
   often one pixel wide) and dilates the rest by ``margin_px``;
2. projects every silhouette geom of the pose carried in as its bounding sphere (a disc of radius
   ``focal * rbound / depth``) into every camera; a geom is *touched* when its disc holds a changed pixel
   in any camera, or lies behind a camera;
3. freezes every DOF whose moving parts (the geoms of the bodies below its joint) are all untouched,
   unless the track is getting worse: when the last frame's IoU fell below ``keep`` times the median of
   the frames before it, nothing is frozen (a pose gone wrong touches none of the changed pixels, and
   freezing it would keep it wrong).

The search holds frozen DOFs at the frame's start pose (see :mod:`silenv.tracking.loop`), so the greedy search's
probes of them are revisits that cost no render. ``frozen_share`` says how much of the search it held.

What it cannot see: a part that moves along its own silhouette (a sphere turning in place, a limb sliding
along its outline) changes no pixel and is frozen; a pose already wrong in a still region stays wrong
until the input there changes. Bounding spheres are generous for long geoms, which freezes less.
"""

from __future__ import annotations

import cv2
import numpy as np

from silenv.core.checks import is_number, is_whole
from silenv.core.exceptions import OptionError
from silenv.model.cameras import CameraRig
from silenv.model.scene import Scene
from silenv.optimizers import Problem
from silenv.tracking.loop import FrameHook
from silenv.tracking.session import FrameRecord

__all__ = ["FrameDifferences"]

_NEIGHBOURS = np.ones((3, 3), np.float32)


class FrameDifferences(FrameHook):
    """Freezes the DOFs whose parts the input shows still; see the module docstring."""

    def __init__(self, scene: Scene, rig: CameraRig, margin_px: int = 2, keep: float = 0.9, window: int = 10):
        if not is_whole(margin_px) or not 0 <= margin_px <= 50:
            raise OptionError(f"frame differences: margin_px must be a whole number from 0 to 50, got {margin_px!r}")
        if not is_number(keep) or not 0 <= keep <= 1:
            raise OptionError(f"frame differences: keep must be a number from 0 to 1, got {keep!r}")
        if not is_whole(window) or window < 1:
            raise OptionError(f"frame differences: window must be a whole number of at least 1, got {window!r}")
        self.keep, self.window = float(keep), int(window)
        self.scene, self.rig, self.margin = scene, rig, int(margin_px)
        model, space = scene.model, scene.pose_space
        geoms = scene.kinematics.geoms
        geom_body = model.geom_bodyid[geoms]
        below = np.zeros((model.nbody, model.nbody), dtype=bool)  # below[b, c]: body c is in b's subtree
        for body in range(model.nbody):
            ancestor = body
            while True:
                below[ancestor, body] = True
                if ancestor == 0:
                    break
                ancestor = int(model.body_parentid[ancestor])
        joint_body = model.jnt_bodyid[space.joint_of_dof]
        self._moves = below[joint_body][:, geom_body]  # (n_dof, G): the DOF moves the geom
        self._grow = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * self.margin + 1,) * 2) if self.margin else None
        self.reset(None, np.random.default_rng(0))

    def reset(self, problem: Problem | None, rng: np.random.Generator) -> None:
        self._previous: np.ndarray | None = None
        self._changed: np.ndarray | None = None
        self._frozen: np.ndarray | None = None
        self._ious: list[float] = []  # IoU of the frames closed so far (the last window + 1)
        self.frames = 0  # frames seen, and DOFs frozen over them
        self.frozen_total = 0

    @property
    def frozen_share(self) -> float:
        """The share of DOF-frames frozen so far in the run (0 before any frame)."""
        return self.frozen_total / (self.frames * self._moves.shape[0]) if self.frames else 0.0

    def observe(self, frame: int, target: np.ndarray) -> None:
        target = np.asarray(target, dtype=bool)
        if self._previous is None or self._previous.shape != target.shape:
            self._changed = None
        else:
            changed = []
            for now, before in zip(target, self._previous, strict=True):
                diff = np.bitwise_xor(now, before).astype(np.uint8)
                count = cv2.filter2D(diff, cv2.CV_8U, _NEIGHBOURS, borderType=cv2.BORDER_CONSTANT)
                diff = (diff & (count >= 2)).astype(np.uint8)
                if self._grow is not None:
                    diff = cv2.dilate(diff, self._grow)
                changed.append(diff.astype(bool))
            self._changed = np.stack(changed)
        self._previous = target.copy()

    def _touched(self, pose: np.ndarray) -> np.ndarray:
        """Per silhouette geom: whether its projected bounding disc holds a changed pixel in any camera."""
        assert self._changed is not None
        scene = self.scene
        pos = scene.geom_positions(pose)[0]  # (G, 3)
        radius = scene.model.geom_rbound[scene.kinematics.geoms]
        touched = np.zeros(len(pos), dtype=bool)
        for camera, changed in zip(self.rig, self._changed, strict=True):
            depth = pos @ camera.R[2] + camera.t[2]
            behind = depth <= 1e-6
            touched |= behind
            ys, xs = np.nonzero(changed)
            if xs.size == 0:
                continue
            uv = camera.project(pos)
            disc = camera.fx * radius / np.where(behind, 1.0, depth) + 0.5
            near = (uv[:, None, 0] - xs[None]) ** 2 + (uv[:, None, 1] - ys[None]) ** 2 <= disc[:, None] ** 2
            touched |= near.any(axis=1)
        return touched

    def _worsening(self) -> bool:
        if len(self._ious) < 2:
            return False
        return self._ious[-1] < self.keep * float(np.median(self._ious[:-1]))

    def frame_done(self, record: FrameRecord) -> None:
        self._ious = [*self._ious[-self.window:], record.iou]

    def propose(self, frame: int, pose: np.ndarray, error: float) -> np.ndarray | None:
        self.frames += 1
        if self._changed is None or self._worsening():
            self._frozen = None
            return None
        touched = self._touched(pose)
        self._frozen = ~(self._moves & touched[None]).any(axis=1)
        self.frozen_total += int(self._frozen.sum())
        return None

    def frozen(self, frame: int) -> np.ndarray | None:
        return self._frozen if self._frozen is not None and self._frozen.any() else None

    def summary(self) -> dict[str, float]:
        return {"frozen_share": self.frozen_share}

    def __repr__(self) -> str:
        return f"FrameDifferences(margin_px={self.margin}, keep={self.keep})"
