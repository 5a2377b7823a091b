"""The budget clock shared by the Gymnasium env and the Tracker: one sequence, one objective, one counter.

A :class:`TrackingSession` shows the target of the current frame and evaluates poses against it. The
frame is over when its render budget is spent (the objective's counter), or, with ``realtime_hz``, when
its wall-clock slot has passed. ``advance()`` then records the frame's estimate (the best pose evaluated
in it) and shows the next frame, the model carrying that estimate in; in real-time mode frames whose slot
passed while the tracker was busy are skipped, and recorded with the carried pose, while a tracker done
early waits for the next frame's slot to begin.

Whoever drives the session (``env.step`` or a batch optimiser in the Tracker) sees the same clock, so the
same search through either door yields the same poses.
"""

from __future__ import annotations

import inspect
import time
import weakref
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from silenv.core.exceptions import InputError, OptionError, UsageError
from silenv.core.limits import REALTIME_HZ_RANGE
from silenv.input.sequences import TargetSequence
from silenv.model.scene import Scene
from silenv.rendering import Renderer
from silenv.tracking.measures import ErrorMeasure
from silenv.tracking.objective import Anchor, Objective

__all__ = ["TrackingSession", "FrameRecord", "initial_pose", "check_first_frame"]


def _hold(callback: Callable[..., Any]) -> weakref.WeakMethod | Callable[..., Any]:
    """How the session keeps a callback: a bound method weakly (its owner, a policy, may go away without
    unsubscribing), anything else as it is; :func:`_held` gives it back."""
    return weakref.WeakMethod(callback) if inspect.ismethod(callback) else callback


def _held(entry: weakref.WeakMethod | Callable[..., Any]) -> Callable[..., Any] | None:
    """The callback :func:`_hold` kept, or None where it was a bound method whose owner is gone."""
    return entry() if isinstance(entry, weakref.WeakMethod) else entry


@dataclass
class FrameRecord:
    """What the tracker made of one frame."""

    frame: int
    pose: np.ndarray
    error: float  # in the run's error measure, plus the frame's anchor cost where it was anchored
    pixel_error: int  # XOR count, whatever the measure
    iou: float
    renders: int
    evaluations: int
    seconds: float
    truth: np.ndarray | None
    skipped: bool = False
    empty_cameras: int = 0  # cameras whose target is empty this frame: the object is out of their view
    camera_iou: np.ndarray | None = None  # IoU per camera, in the rig's order


def initial_pose(scene: Scene, sequence: TargetSequence, rng: np.random.Generator,
                 init_noise: float = 0.0) -> np.ndarray:
    """The true first pose if known, else the default; plus Gaussian noise of ``init_noise`` steps per DOF."""
    space = scene.pose_space
    if not (np.isfinite(init_noise) and init_noise >= 0):
        raise OptionError(f"init_noise is a standard deviation in step units and must be >= 0, got {init_noise}")
    truth = sequence.truth(0)
    start = space.default.copy() if truth is None else truth
    if init_noise:
        start = start + rng.normal(0.0, init_noise, space.n_dof) * space.steps
    return space.clip(start)


def check_first_frame(sequence: TargetSequence, target: np.ndarray, cameras: list[str]) -> None:
    """Refuse (InputError) a first frame ``target`` (bool, ``(n_cameras, H, W)``) in which a camera sees no
    object, saying what to check for this kind of input (``sequence.empty_view_hint``)."""
    empty = [cameras[c] for c in np.flatnonzero(~target.any(axis=(1, 2)))]
    if empty:
        raise InputError(f"the first frame shows no object in camera(s) {empty}: {sequence.empty_view_hint}; no "
                         "camera may start without seeing it")


class TrackingSession:
    """Targets frame by frame, an objective under ``renders_per_frame`` (or ``realtime_hz``), and the records.

    ``clock`` and ``sleep`` are the wall clock of real-time mode (``time.perf_counter`` and ``time.sleep``);
    tests give a simulated one.
    """

    def __init__(self, sequence: TargetSequence, renderer: Renderer, renders_per_frame: int = 150,
                 error: str | ErrorMeasure = "xor", realtime_hz: float | None = None,
                 clock: Callable[[], float] = time.perf_counter, sleep: Callable[[float], None] = time.sleep):
        low, high = REALTIME_HZ_RANGE
        if realtime_hz is not None and not (np.isfinite(realtime_hz) and low <= realtime_hz <= high):
            raise OptionError(f"realtime_hz must be a number of frames per second from {low:g} to {high:g}, got "
                              f"{realtime_hz}")
        self.sequence = sequence
        self.renderer = renderer
        self.realtime_hz = realtime_hz
        self.renders_per_frame = renders_per_frame
        self.objective = Objective(renderer, error, self.budget(renders_per_frame, realtime_hz))
        self._clock, self._sleep = clock, sleep
        self._listeners: list[weakref.WeakMethod | Callable[[FrameRecord], None]] = []
        self.records: list[FrameRecord] = []
        self.frame = -1
        self.done = True
        self.pose = renderer.scene.pose_space.default.copy()
        self.error = np.inf
        self._t0 = self._frame_start = 0.0
        self._anchors: weakref.WeakMethod | Callable[[np.ndarray], Anchor | None] | None = None  # see anchors

    def add_listener(self, callback: Callable[[FrameRecord], None]) -> None:
        """Call ``callback(record)`` for every frame the session closes, skipped ones included, as it closes it.

        A bound method is held weakly, so a listener's owner (a policy) may go away without unsubscribing.
        """
        self._listeners.append(_hold(callback))

    def _notify(self, record: FrameRecord) -> None:
        alive = []
        for entry in self._listeners:
            callback = _held(entry)
            if callback is not None:
                callback(record)
                alive.append(entry)
        self._listeners = alive

    @staticmethod
    def budget(renders_per_frame: int, realtime_hz: float | None) -> int | None:
        """Renders per frame the objective counts and a search may plan with: none under a wall-clock rate,
        where time ends the frame. The one place this is decided."""
        return None if realtime_hz else int(renders_per_frame)

    @property
    def search_budget(self) -> int | None:
        return self.objective.renders_per_frame

    # --- the clock ----------------------------------------------------------------------------------------
    def start(self, initial_pose: np.ndarray) -> float:
        """Show frame 0 and evaluate the initial pose (one render); returns its error.

        The pose is clipped into the bounds (validation lets it be 1e-9 outside), so every pose the session
        holds is inside them.
        """
        space = self.renderer.scene.pose_space
        pose = space.clip(space.validate(initial_pose)[0])[0]
        if self.realtime_hz:
            for i in range(self.sequence.n_frames):  # the camera's work, not the tracker's: done before the clock
                self.sequence.target(i)
        self.records, self.done = [], False
        self._show(0, carry=None)
        check_first_frame(self.sequence, self.objective.target, self.renderer.rig.names)
        self.error = float(self.objective.evaluate(pose))
        self.pose = pose.copy()
        self._t0 = self._frame_start
        return self.error

    def _show(self, frame: int, carry: np.ndarray | None, searched: bool = True) -> None:
        """Show ``frame``, anchored where :attr:`anchors` is set and the frame is ``searched`` (not skipped)."""
        self.frame = frame
        target = self.sequence.target(frame)
        anchors = self.anchors if searched else None
        if anchors is None:
            self.objective.set_target(target, carry=carry)
            self._frame_start = self._clock()
            return
        self._frame_start = self._clock()  # the anchor is the tracker's work: its time counts in the frame's slot
        self.objective.set_target(target, carry=carry, anchor=anchors(self.objective.check_target(target)))

    @property
    def anchors(self) -> Callable[[np.ndarray], Anchor | None] | None:
        """Each shown frame's :class:`~silenv.tracking.objective.Anchor` from its target silhouettes (None from it:
        that frame is not anchored), or None: no anchors. Set by the tracker that drives the session; from the next
        frame shown. A bound method is held weakly, as listeners are: it lapses with its object (a policy's
        network), so a session is not left anchored by a policy that is gone."""
        return None if self._anchors is None else _held(self._anchors)

    @anchors.setter
    def anchors(self, anchors: Callable[[np.ndarray], Anchor | None] | None) -> None:
        self._anchors = None if anchors is None else _hold(anchors)

    def _slot_end(self) -> float:
        assert self.realtime_hz is not None
        return self._t0 + (self.frame + 1) / self.realtime_hz

    @property
    def frame_over(self) -> bool:
        if self.realtime_hz:
            return self._clock() >= self._slot_end()
        return self.objective.exhausted

    @property
    def budget_left(self) -> float:
        """Fraction of the frame's budget (renders, or wall-clock time in real-time mode) still left."""
        if self.realtime_hz:
            return float(np.clip((self._slot_end() - self._clock()) * self.realtime_hz, 0.0, 1.0))
        return self.objective.renders_left_fraction

    def grant(self, renders: int) -> None:
        """Add ``renders`` to the current frame's budget (loss recovery); nothing under a wall clock."""
        if renders and not self.realtime_hz:
            self.objective.grant(renders)

    def evaluate(self, poses: np.ndarray, keep_silhouettes: bool = False) -> np.ndarray | float:
        self._check_running()
        return self.objective.evaluate(poses, keep_silhouettes)

    def evaluate_affordable(self, poses: np.ndarray) -> np.ndarray:
        """Errors of the leading poses of a batch that the frame's renders left pay for (maybe none)."""
        self._check_running()
        return self.objective.evaluate_affordable(poses)

    def evaluate_affordable_by_chain(self, poses: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        """:meth:`evaluate_affordable`, and the evaluated poses' differing pixels by kinematic chain (see
        :meth:`Objective.evaluate_affordable_by_chain`)."""
        self._check_running()
        return self.objective.evaluate_affordable_by_chain(poses)

    def _check_running(self) -> None:
        if self.done:
            raise UsageError("the sequence is over; start() the session again")

    def move(self, pose: np.ndarray) -> float:
        """Evaluate ``pose`` and make it the model's current pose (what ``env.step`` does); returns its error."""
        self.error = float(self.evaluate(pose, keep_silhouettes=True))
        self.pose = np.array(pose, dtype=np.float64)
        return self.error

    def truth(self) -> np.ndarray | None:
        return self.sequence.truth(self.frame)

    def advance(self) -> list[FrameRecord]:
        """Close the current frame, carrying its best pose into the next.

        Returns the records this closed: the frame's own, then any frames skipped in real-time mode.
        :attr:`done` tells whether the sequence is over.
        """
        self._check_running()
        obj = self.objective
        best = obj.best_pose if obj.best_pose is not None else self.pose
        closed = [FrameRecord(self.frame, best.copy(), float(obj.best_error), obj.pixel_error(best), obj.iou(best),
                              obj.renders_used,
                              obj.evaluations, self._clock() - self._frame_start, self.truth(),
                              empty_cameras=len(obj.empty_cameras), camera_iou=obj.camera_ious(best))]
        following = self.frame + 1
        if self.realtime_hz:
            now = self._clock() - self._t0
            following = max(following, int(now * self.realtime_hz))
            if following < self.sequence.n_frames and now < following / self.realtime_hz:
                self._sleep(following / self.realtime_hz - now)  # the next frame has not been filmed yet
        for skipped in range(self.frame + 1, min(following, self.sequence.n_frames)):
            self._show(skipped, carry=best, searched=False)  # (no anchor: nothing searches it)
            err = float(obj.evaluate(best))
            closed.append(FrameRecord(skipped, best.copy(), err, obj.pixel_error(best), obj.iou(best), 0, 0, 0.0,
                                      self.truth(), True, len(obj.empty_cameras), obj.camera_ious(best)))
        self.records.extend(closed)
        for record in closed:
            self._notify(record)
        self.done = following >= self.sequence.n_frames
        if not self.done:
            self._show(following, carry=best)
        self.pose = best.copy()
        self.error = float(obj.evaluate(best))  # free: evaluated in this frame, or carried into the next
        return closed
