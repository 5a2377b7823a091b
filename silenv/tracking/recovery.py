"""Loss detection and recovery: notice that the track is lost and restart it from several hypotheses.

:class:`LossRecovery` is a :class:`~silenv.tracking.loop.FrameHook`, so every optimiser gets it through either door.

Detection, after each frame: a frame is *bad* when its IoU (all cameras) or the IoU of any one camera (a
pose that only overlaps the input locally, e.g. in the view where the object moved along the line of
sight) falls below ``drop`` times its reference level, or below ``floor``. The reference is the higher of
the median IoU of the last ``window`` good frames and that of the first ``window`` good frames of the run
(so a slow drift, which drags the recent median down with it, is still caught); the first frame, which
has no reference yet, counts good. A *sudden* fall also makes a frame bad: its IoU below ``sudden`` times
the recent median alone (a brusque turn that leaves much of the outline overlapping, which ``drop`` misses),
once that median is of at least :data:`SUDDEN_AFTER` good frames (one noisy frame is no level to fall from).
``patience`` bad frames in a row make a loss; a good frame during its recovery frames recovers it. A loss whose
last recovery frame meets the ``drop`` rule but not the ``sudden`` one counts recovered too, at a new level:
the recent median starts again from that frame (the object may show less of itself in its new pose). A loss
below the ``drop`` level after its recovery frames is given up on: the good-frame history (both medians) is
cleared, so the level the track settled at becomes the reference (the object may simply show less of itself
now) and the hook does not spend extra renders on every frame.

Recovery, for the next ``frames`` frames (or until a frame is good again): the search first evaluates a
batch of hypotheses, then the optimiser refines the best of them and of the pose carried in, with
``extra_renders`` added to each such frame's budget (a real-time run pays for them in time). The
hypotheses:

- the last good pose, the pose carried in and the first frame's pose (the start pose), as they are;
- in the first recovery frame, the last good pose turned by every combination of the ``grid_deg``
  offsets about each root rotation (125 poses for the default five offsets and three axes), the
  articulation kept; in later ones, ``samples`` poses drawn uniformly within the grid's span instead;
- all of them also placed by a *global fit*: the 3D point closest to the rays through the input
  silhouettes' centroids in every camera (:func:`silhouette_centre`; with one camera, at the last good
  pose's depth) is where the object is; each hypothesis's root moves so that its geometric centre (the
  silhouette geoms' centres weighted by their bounding volumes, from the kinematics: no render) sits there,
  and in later frames also by up to ``translation_spread`` steps at random.

With a learned guess (``guess``, a :class:`~silenv.tracking.initialise.FirstGuess`: run setting
``recovery_guess``, a proposal network, e.g. the shipped ``learned:hand-recovery``), each batch of hypotheses is
followed by ``guess_rounds`` rounds of error feedback (:meth:`LossRecovery.refine`): the ``guess_keep``
best poses of the last round each move by the network's correction, read from the input and the model's
silhouettes at that pose, and are tried as they are and placed by the global fit. The model's silhouettes
are drawn again (``draw``) only for poses the loop has just evaluated and counted, as a tracker that kept
its renders would have them (under a wall clock, ``realtime_hz``, the drawing takes frame time like
everything else); each new pose tried costs a render of the frame's budget. The first recovery frame's
batch of hypotheses (131 poses with the default grid) must fit in the frame's budget with its extra renders
for the rounds to follow it in that frame: ``renders_per_frame`` of at least 66 with the run setting's
extra renders (as many again).

What it cannot do: the global fit only moves the root; an object that turned far (more than the spread)
or changed its articulation entirely is found only when a sampled or the start hypothesis lands in its
basin. A model without free-floating root translation (a fixed base) gets no global fit.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from silenv.core.checks import is_number, is_whole
from silenv.core.exceptions import OptionError
from silenv.model.cameras import CameraRig
from silenv.model.pose_space import TRANSLATION
from silenv.model.scene import Scene
from silenv.optimizers import Problem
from silenv.tracking.initialise import GRID_DEG, GUESS_ROUNDS, FirstGuess, rotation_grid, silhouette_moments
from silenv.tracking.loop import FrameHook
from silenv.tracking.session import FrameRecord

__all__ = ["LossRecovery", "RecoveryEvent", "silhouette_centre", "SUDDEN_AFTER"]

SUDDEN_AFTER = 3  # good frames in the recent median before a sudden fall from it counts


@dataclass
class RecoveryEvent:
    """One loss the hook acted on: the frame it was detected at, the frame it was recovered at (a good frame
    within its recovery frames, or its last recovery frame back above the ``drop`` level: held at a new level;
    None: not yet), or the frame it was given up at (its recovery frames spent below the ``drop`` level)."""

    detected: int
    recovered: int | None = None
    given_up: int | None = None


def silhouette_centre(rig: CameraRig, target: np.ndarray, prior: np.ndarray) -> np.ndarray | None:
    """The 3D point closest (least squares) to the rays through each camera's silhouette centroid.

    ``prior`` is a point the answer is pulled towards with a small weight, which fixes the depth that one
    camera alone cannot see. Lens distortion is ignored. None when no camera sees the object.
    """
    centroids = silhouette_moments(np.asarray(target, dtype=bool))[:, :2]
    a = 1e-3 * np.eye(3)
    b = 1e-3 * np.asarray(prior, dtype=np.float64)
    seen = False
    for camera, (u, v) in zip(rig, centroids, strict=True):
        if not np.isfinite(u):
            continue
        d = camera.R.T @ np.linalg.solve(camera.K, np.array([u, v, 1.0]))
        d /= np.linalg.norm(d)
        p = np.eye(3) - np.outer(d, d)
        a += p
        b += p @ camera.center
        seen = True
    return np.linalg.solve(a, b) if seen else None


class LossRecovery(FrameHook):
    """Detects a lost track and restarts the search from hypotheses; see the module docstring.

    ``events`` lists the losses acted on in the current run. ``guess`` needs ``draw``, the model's silhouettes
    ``(B, n_cameras, H, W)`` of poses ``(B, n_dof)`` (the fitted model's ``Renderer.render``).
    """

    def __init__(self, scene: Scene, rig: CameraRig, extra_renders: int = 300, drop: float = 0.8,
                 sudden: float = 0.9, floor: float = 0.3, patience: int = 2, frames: int = 3, samples: int = 60,
                 grid_deg: tuple[float, ...] = GRID_DEG, translation_spread: float = 3.0, window: int = 10,
                 guess: FirstGuess | None = None, draw: Callable[[np.ndarray], np.ndarray] | None = None,
                 guess_rounds: int = GUESS_ROUNDS, guess_keep: int = 8):
        for name, value, low, high in (("drop", drop, 0.0, 1.0), ("sudden", sudden, 0.0, 1.0),
                                       ("floor", floor, 0.0, 1.0)):
            if not is_number(value) or not low <= value <= high:
                raise OptionError(f"loss recovery: {name} must be a number from {low:g} to {high:g}, got {value!r}")
        for name, value, low in (("extra_renders", extra_renders, 0), ("patience", patience, 1),
                                 ("frames", frames, 1), ("samples", samples, 0), ("window", window, 1),
                                 ("guess_rounds", guess_rounds, 1), ("guess_keep", guess_keep, 1)):
            if not is_whole(value) or value < low:
                raise OptionError(f"loss recovery: {name} must be a whole number of at least {low}, got {value!r}")
        if not is_number(translation_spread) \
                or not 0 <= translation_spread < float("inf"):
            raise OptionError(f"loss recovery: translation_spread must be a number of at least 0, got "
                              f"{translation_spread!r}")
        try:
            degrees: tuple[float, ...] = tuple(float(d) for d in grid_deg)
        except (TypeError, ValueError):
            degrees = ()
        if not degrees or not all(np.isfinite(degrees)):
            raise OptionError(f"loss recovery: grid_deg must be a non-empty list of angles in degrees, got "
                              f"{grid_deg!r}")
        if guess is not None and draw is None:
            raise OptionError("loss recovery: a learned guess needs draw, the model's silhouettes of poses (the "
                              "fitted model's Renderer.render)")
        self.scene, self.rig = scene, rig
        self.guess, self.draw = guess, draw
        self.guess_rounds, self.guess_keep = int(guess_rounds), int(guess_keep)
        self.space = space = scene.pose_space
        self.extra = int(extra_renders)
        self.drop, self.sudden, self.floor = float(drop), float(sudden), float(floor)
        self.patience, self.frames = int(patience), int(frames)
        self.samples = int(samples)
        self.translation_spread = float(translation_spread)
        self.window = int(window)
        root = space.levels[0]
        self._root_rotation = root[space.is_rotation[root]]
        self._root_translation = root[[space.kinds[i] == TRANSLATION for i in root]]
        xyz = [next((i for i in self._root_translation if space.names[i].endswith(f"_t{a}")), None) for a in "xyz"]
        self._xyz = np.array(xyz, dtype=np.int64) if all(i is not None for i in xyz) else None
        self._grid = rotation_grid([degrees] * self._root_rotation.size)
        self._span = np.radians(max(abs(d) for d in degrees))
        self.reset(None, np.random.default_rng(0))

    def reset(self, problem: Problem | None, rng: np.random.Generator) -> None:
        self.rng = rng
        self.events: list[RecoveryEvent] = []
        self._good: deque[float] = deque(maxlen=self.window)
        self._first: list[float] = []  # the first `window` good IoUs: the level the track started at
        self._good_camera: deque[np.ndarray] = deque(maxlen=self.window)
        self._last_good: np.ndarray | None = None
        self._start: np.ndarray | None = None
        self._bad_run = 0
        self._recovering = 0
        self._acting = False
        self._rebase = False
        self._target: np.ndarray | None = None
        self._rounds_left = 0
        self._centre: np.ndarray | None = None

    @property
    def recovering(self) -> bool:
        """Whether the hook is acting on a loss now."""
        return self._recovering > 0

    def observe(self, frame: int, target: np.ndarray) -> None:
        self._target = target

    def _geometric_centres(self, poses: np.ndarray) -> np.ndarray:
        """``(B, 3)``: the mean of the silhouette geoms' centres, each weighted by its bounding volume."""
        positions = self.scene.geom_positions(poses)
        weight = self.scene.model.geom_rbound[self.scene.kinematics.geoms] ** 3
        return (positions * weight[None, :, None]).sum(axis=1) / weight.sum()

    def _centred(self, poses: np.ndarray, centre: np.ndarray | None) -> np.ndarray:
        """``poses (B, n_dof)`` with the root moved so that their geometric centres sit at ``centre``."""
        if centre is None or self._xyz is None:
            return poses
        out = poses.copy()
        out[:, self._xyz] += centre - self._geometric_centres(poses)
        return self.space.clip(out)

    def propose(self, frame: int, pose: np.ndarray, error: float) -> np.ndarray | None:
        self._acting = self._recovering > 0 and self._last_good is not None
        if not self._acting:
            return None
        assert self._last_good is not None
        self._recovering -= 1
        if self._recovering == 0:  # the last try: if it fails, what follows becomes the new reference
            self._rebase = True
        good = self._last_good
        centre = None
        if self._xyz is not None and self._target is not None:
            centre = silhouette_centre(self.rig, self._target, self._geometric_centres(good[None])[0])
        self._centre = centre
        self._rounds_left = self.guess_rounds if self.guess is not None else 0
        starts = [good, pose] + ([self._start] if self._start is not None else [])
        first = self._recovering == self.frames - 1
        if first:  # the first recovery frame: the grid of root rotations
            turned = np.repeat(good[None], len(self._grid), axis=0)
            turned[:, self._root_rotation] += self._grid
        else:  # later ones: new draws within the grid's span, not the grid again
            turned = np.repeat(good[None], self.samples, axis=0)
            turned[:, self._root_rotation] += self.rng.uniform(-self._span, self._span,
                                                               (self.samples, self._root_rotation.size))
        centred = self._centred(np.concatenate([np.stack(starts), self.space.clip(turned)]), centre)
        if self._root_translation.size and not first:
            centred[len(starts):, self._root_translation] += self.rng.uniform(
                -1, 1, (len(centred) - len(starts), self._root_translation.size)) \
                * self.translation_spread * self.space.steps[self._root_translation]
        return self.space.clip(np.concatenate([np.stack(starts), centred]))

    def refine(self, frame: int, poses: np.ndarray, errors: np.ndarray) -> np.ndarray | None:
        """A round of the learned guess from the best poses of the last round (see the module)."""
        if not self._acting or self._rounds_left <= 0 or self._target is None or not errors.size:
            return None
        assert self.guess is not None and self.draw is not None
        self._rounds_left -= 1
        finite = np.flatnonzero(np.isfinite(errors))
        if not finite.size:
            return None
        order = finite[np.argsort(errors[finite], kind="stable")]  # best first
        first = np.unique(poses[order], axis=0, return_index=True)[1]  # each distinct pose once
        kept = poses[order[np.sort(first)[: self.guess_keep]]]
        models = self.draw(kept)  # evaluated in this frame already: drawn again, not charged
        moved = self.space.clip(np.stack([self.guess(self._target, m, p) for m, p in zip(models, kept, strict=True)]))
        return np.concatenate([moved, self._centred(moved, self._centre)])

    def extra_renders(self, frame: int) -> int:
        return self.extra if self._acting else 0

    @property
    def _in_loss(self) -> bool:
        """Whether the last loss is still neither recovered nor given up."""
        return bool(self.events) and self.events[-1].recovered is None and self.events[-1].given_up is None

    def _is_bad(self, record: FrameRecord, sudden: bool = True) -> bool:
        """Whether ``record`` is a bad frame: by the ``drop`` rule, and by the ``sudden`` one unless told not to."""
        if not self._good:  # the first frame (or the first after giving up) sets the level
            return False
        recent = float(np.median(self._good))
        reference = max(recent, float(np.median(self._first))) if self._first else recent
        if record.iou < max(self.floor, self.drop * reference):
            return True
        if sudden and len(self._good) >= SUDDEN_AFTER and record.iou < self.sudden * recent:
            return True
        if record.camera_iou is None or not self._good_camera:
            return False
        per_camera = np.median(np.stack(self._good_camera), axis=0)
        return bool(np.any(record.camera_iou < np.maximum(self.floor, self.drop * per_camera)))

    def _keep_good(self, record: FrameRecord) -> None:
        self._good.append(record.iou)
        if len(self._first) < self.window:
            self._first.append(record.iou)
        if record.camera_iou is not None:
            self._good_camera.append(np.asarray(record.camera_iou, dtype=np.float64))
        self._last_good = record.pose.copy()
        self._bad_run = 0

    def frame_done(self, record: FrameRecord) -> None:
        if self._start is None:
            self._start = record.pose.copy()
        if self._rebase and self._recovering == 0:
            self._rebase = False
            if self._is_bad(record, sudden=False):  # not found: the level it settled at is the reference from here
                self._good.clear()
                self._first.clear()
                self._good_camera.clear()
                self.events[-1].given_up = record.frame
                self._keep_good(record)
                return
            if self._is_bad(record):  # back above the drop level, not the recent one: held at a new level
                self._good.clear()
                self._good_camera.clear()
                self.events[-1].recovered = record.frame
                self._keep_good(record)
                return
        if not self._is_bad(record):
            if self._in_loss:
                self.events[-1].recovered = record.frame
                self._recovering = 0
            self._keep_good(record)
            return
        self._bad_run += 1
        if self._bad_run >= self.patience and self._recovering == 0:
            if not self._in_loss:
                self.events.append(RecoveryEvent(record.frame))
            self._recovering = self.frames
            self._bad_run = 0

    def summary(self) -> dict[str, int]:
        return {"recovery_attempts": len(self.events),
                "recovery_successes": sum(e.recovered is not None for e in self.events)}

    def __repr__(self) -> str:
        guess = f", guess_rounds={self.guess_rounds}, guess_keep={self.guess_keep}" if self.guess is not None else ""
        return (f"LossRecovery(extra_renders={self.extra}, drop={self.drop}, sudden={self.sudden}, "
                f"patience={self.patience}, frames={self.frames}, samples={self.samples}{guess})")
