"""Wrappers that make the tracking env train well with stable-baselines3, and the standard training stack.

The raw :class:`~silenv.learning.env.SilhouetteTrackingEnv` is made for search: its actions are increments in DOF
units as wide as each DOF's span, "wait for the next frame" is the all-zero action, and its pose
observation mixes metres and radians. The wrappers here give a policy what it trains well on:

- :class:`StepActions`: actions in ``[-1, 1]`` scaled to a few search steps per DOF, plus a switch that
  commits the pose and waits for the next frame;
- :class:`DiscreteMoves`: one search step up or down on one DOF, or wait (for DQN);
- :class:`NormalizedPose`: the pose observation in ``[-1, 1]`` by the DOF bounds;
- :class:`DifferenceImage`, :class:`CropAround`, :class:`Downsample`: variants of the image observations;
- :class:`Curriculum`: motion speed and start noise that grow as the returns do.

:func:`make_training_env` stacks them, and is the entry point of the registered ids
``silenv/HandTrackingRL-v0`` and ``silenv/BodyTrackingRL-v0``. Every wrapper records its constructor
arguments (gymnasium's ``RecordConstructorArgs``), so ``env.spec`` names the whole stack.

Image observations stay ``uint8`` ``(n_cameras, H, W)`` boxes in ``[0, 255]``: stable-baselines3 reads them
as channel-first images (one channel per camera) and scales them by 1/255. Its default ``NatureCNN`` needs
images of at least 36x36 pixels: smaller ones need another feature extractor.

None of these wrappers draws randomness: the stack is as reproducible as the env under it.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping, Sequence
from typing import Any, SupportsFloat

import cv2
import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.utils import RecordConstructorArgs
from gymnasium.wrappers import TimeLimit

from silenv.core.checks import is_flag, is_number, whole
from silenv.core.exceptions import OptionError, PoseError
from silenv.learning.env import SilhouetteTrackingEnv
from silenv.model.pose_space import PoseSpace
from silenv.tracking.config import RunConfig

__all__ = ["StepActions", "DiscreteMoves", "NormalizedPose", "DifferenceImage", "CropAround", "Downsample", "NewMotion",
           "Curriculum", "make_training_env", "IMAGE_VARIANTS", "CURRICULUM_OPTIONS", "DIFFERENCE_CODES"]

IMAGE_VARIANTS = ("full", "difference", "crop")
_MAX_CROP, _MAX_MARGIN = 1024, 10.0  # beyond these a crop is a mistake (and its images would fill memory)
CURRICULUM_OPTIONS = ("speed", "init_noise")  # the env's reset options a curriculum level may set
# the difference image's values: model minus target (1, 0, -1) as int8, seen as uint8
DIFFERENCE_CODES = {"agree": 0, "model_only": 127, "target_only": 255}
# an increment that rounds to nothing would read as "wait": it is sent as this much on the first DOF instead,
# far below the objective's pose resolution (1e-9), so the env sees the same pose again
_NUDGE = 1e-12
_ON = 128  # a resized 0/255 pixel at least this bright covered at least half of its source pixels


def _pose_space(env: gym.Env) -> PoseSpace:
    scene = getattr(env.unwrapped, "scene", None)
    if scene is None:
        raise OptionError(f"this wrapper needs silenv's tracking env (SilhouetteTrackingEnv) under it, not "
                          f"{type(env.unwrapped).__name__}")
    return scene.pose_space


def _dict_space(env: gym.Env, keys: Sequence[str], wrapper: str) -> dict[str, gym.Space]:
    """The Dict observation's spaces, refusing one without any of ``keys``."""
    space = env.observation_space
    if not isinstance(space, spaces.Dict) or not any(k in space.spaces for k in keys):
        raise OptionError(f"{wrapper} needs a Dict observation with {' or '.join(map(repr, keys))}; got {space}")
    return dict(space.spaces)


def _image_box(shape: tuple[int, ...]) -> spaces.Box:
    return spaces.Box(0, 255, shape, dtype=np.uint8)


def _binarise(resized: np.ndarray) -> np.ndarray:
    return np.where(resized >= _ON, np.uint8(255), np.uint8(0))


def _resize(images: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """Area-resize ``(n, H, W)`` uint8 images to ``size`` (W, H) in one call: ``(n, H', W')``."""
    width, height = size
    resized = cv2.resize(np.ascontiguousarray(images.transpose(1, 2, 0)), (width, height),
                         interpolation=cv2.INTER_AREA)
    return resized.reshape(height, width, -1).transpose(2, 0, 1)


def _check_number(name: str, value: object, positive: bool = True) -> float:
    if not is_number(value) \
            or not math.isfinite(value) or (positive and value <= 0):
        raise OptionError(f"{name} must be a {'positive ' if positive else ''}finite number, got {value!r}")
    return float(value)


class StepActions(gym.ActionWrapper, RecordConstructorArgs):
    """Actions in ``[-1, 1]``: increments of up to ``max_steps`` search steps per DOF, and a commit switch.

    **Action**: ``Box(-1, 1, (n_dof + 1,), float32)``. Entries ``0 .. n_dof-1`` times ``max_steps`` times the
    DOF's search step (``pose_space.steps``, the step the greedy search nudges it by) are the increment sent
    to the env; the last entry is the switch: above 0 it commits the current pose as the answer for this
    frame and waits for the next one (the env gets the all-zero action; the increment is ignored), at 0 or
    below the increment is applied. Values outside ``[-1, 1]`` are clipped to it; NaN or infinity raise
    :class:`~silenv.core.exceptions.PoseError`. An increment of exactly zero with the switch off is a step that
    keeps the pose (a revisit: no render, no reward) and does not wait: it is sent as a 1e-12 nudge on the
    first DOF, below the objective's pose resolution, since the env reads an all-zero action as "wait".

    The observation and reward are the env's.
    """

    def __init__(self, env: gym.Env, max_steps: float = 3.0):
        RecordConstructorArgs.__init__(self, max_steps=max_steps)
        gym.ActionWrapper.__init__(self, env)
        self.max_steps = _check_number("max_steps", max_steps)
        space = _pose_space(env)
        self.n_dof = space.n_dof
        self.scale = self.max_steps * space.steps  # DOF units per unit of action, float64
        self.action_space = spaces.Box(-1.0, 1.0, (self.n_dof + 1,), dtype=np.float32)

    def action(self, action: Any) -> np.ndarray:
        try:
            act = np.asarray(action, dtype=np.float64)
        except (TypeError, ValueError):
            raise PoseError(f"an action is {self.n_dof + 1} numbers, got {action!r:.80}") from None
        if act.shape != (self.n_dof + 1,):
            raise PoseError(f"action must be {self.n_dof} increments and the commit switch, shape "
                            f"({self.n_dof + 1},); got {act.shape}")
        if not np.all(np.isfinite(act)):
            raise PoseError(f"action contains NaN or infinity at entry {int(np.argmin(np.isfinite(act)))}")
        if act[-1] > 0:
            return np.zeros(self.n_dof)
        increment = np.clip(act[:-1], -1.0, 1.0) * self.scale
        if not np.any(increment):
            increment[0] = _NUDGE
        return increment


class DiscreteMoves(gym.ActionWrapper, RecordConstructorArgs):
    """``Discrete(2 * n_dof + 1)`` actions, for DQN: one search step on one DOF, or wait.

    Action ``k < 2 * n_dof`` moves DOF ``k // 2`` by one search step (``pose_space.steps``), up for even
    ``k`` and down for odd ``k``; action ``2 * n_dof`` waits for the next frame (the env's all-zero action).
    A move beyond a bound stops at it (the env clips), which revisits the pose: no render, no reward.
    The observation and reward are the env's.
    """

    def __init__(self, env: gym.Env):
        RecordConstructorArgs.__init__(self)
        gym.ActionWrapper.__init__(self, env)
        space = _pose_space(env)
        self.n_dof = space.n_dof
        self.steps = space.steps.copy()
        self.action_space = spaces.Discrete(2 * self.n_dof + 1)

    def action(self, action: Any) -> np.ndarray:
        given = np.asarray(action)
        if given.shape != () or not np.issubdtype(given.dtype, np.integer) or not 0 <= int(given) <= 2 * self.n_dof:
            raise PoseError(f"action must be a whole number from 0 to {2 * self.n_dof}, got {action!r:.80}")
        increment = np.zeros(self.n_dof)
        k = int(given)
        if k < 2 * self.n_dof:
            increment[k // 2] = self.steps[k // 2] if k % 2 == 0 else -self.steps[k // 2]
        return increment


class NormalizedPose(gym.ObservationWrapper, RecordConstructorArgs):
    """The ``pose`` observation mapped linearly from the DOF bounds to ``[-1, 1]``; other keys unchanged.

    **Observation**: the env's ``Dict`` with ``pose`` ``Box(-1, 1, (n_dof,), float32)``: ``-1`` at the scene's
    lower bound, ``+1`` at its upper, ``2 * (pose - lower) / (upper - lower) - 1`` between, clipped (real
    input widens the translations' bounds to the cameras' view, :mod:`silenv.model.view_bounds`; beyond the
    scene's own the value saturates, so a policy sees poses as it was trained to). ``info["pose"]`` keeps the
    exact pose in DOF units.
    """

    def __init__(self, env: gym.Env):
        RecordConstructorArgs.__init__(self)
        gym.ObservationWrapper.__init__(self, env)
        space = _pose_space(env)
        inner = _dict_space(env, ("pose",), "NormalizedPose")
        self.lower, self.span = space.scene_lower.copy(), space.scene_upper - space.scene_lower
        self.observation_space = spaces.Dict({**inner, "pose": spaces.Box(-1.0, 1.0, (space.n_dof,),
                                                                          dtype=np.float32)})

    def observation(self, observation: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        unit = 2.0 * (observation["pose"].astype(np.float64) - self.lower) / self.span - 1.0
        return {**observation, "pose": np.clip(unit, -1.0, 1.0).astype(np.float32)}


class DifferenceImage(gym.ObservationWrapper, RecordConstructorArgs):
    """The silhouettes' difference, model minus target, as one image per camera.

    **Observation**: the env's ``Dict`` with ``difference`` ``Box(0, 255, (n_cameras, H, W), uint8)``:
    model minus target (1, 0 or -1 per pixel) written as int8 and read as uint8 (:data:`DIFFERENCE_CODES`):
    0 where both agree (both on or both off), 127 where only the model covers the pixel, 255 where only the
    target does. ``target`` and ``model`` are dropped unless ``keep_silhouettes``: the difference alone does
    not tell where both are on.
    """

    _CODES = np.array([DIFFERENCE_CODES["agree"], DIFFERENCE_CODES["target_only"],  # index 2 * model + target
                       DIFFERENCE_CODES["model_only"], DIFFERENCE_CODES["agree"]], dtype=np.uint8)

    def __init__(self, env: gym.Env, keep_silhouettes: bool = False):
        RecordConstructorArgs.__init__(self, keep_silhouettes=keep_silhouettes)
        gym.ObservationWrapper.__init__(self, env)
        inner = _dict_space(env, ("target",), "DifferenceImage")
        if "target" not in inner or "model" not in inner or "difference" in inner:
            raise OptionError(f"DifferenceImage needs 'target' and 'model' images and no 'difference' yet; got "
                              f"{env.observation_space}")
        self.keep_silhouettes = bool(keep_silhouettes)
        shape = inner["model"].shape
        assert shape is not None
        if not self.keep_silhouettes:
            del inner["target"], inner["model"]
        self.observation_space = spaces.Dict({**inner, "difference": _image_box(shape)})

    def observation(self, observation: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        model, target = observation["model"] >= _ON, observation["target"] >= _ON
        out = {**observation, "difference": self._CODES[2 * model.view(np.uint8) + target.view(np.uint8)]}
        if not self.keep_silhouettes:
            del out["target"], out["model"]
        return out


class CropAround(gym.ObservationWrapper, RecordConstructorArgs):
    """``target`` and ``model`` cropped around both silhouettes and resized to ``size`` (W, H).

    Per camera, the box is the bounding box of the union of the target's and the model's silhouettes,
    grown by ``margin`` times its width and height on each side, then widened or heightened about its centre
    to the aspect ratio of ``size``; the target and the model of that camera are cropped by the same box
    (where it leaves the image the crop is background) and area-resized to ``size`` with OpenCV, then
    re-binarised (a pixel is on where it covered at least half on). A camera that sees neither silhouette
    keeps its whole image, resized. The crop removes where the object is and how large it looks: the
    boxes, ``(n_cameras, 4)`` ``[x0, y0, x1, y1]`` in pixels of the full image (end exclusive, maybe beyond
    it), are in ``info["crop_boxes"]``, not in the observation.

    **Observation**: the env's ``Dict`` with ``target`` and ``model`` ``Box(0, 255, (n_cameras, H, W), uint8)``
    at ``size``; the other keys unchanged.
    """

    def __init__(self, env: gym.Env, size: Sequence[int] = (48, 48), margin: float = 0.1):
        RecordConstructorArgs.__init__(self, size=size, margin=margin)
        gym.ObservationWrapper.__init__(self, env)
        inner = _dict_space(env, ("target",), "CropAround")
        if "target" not in inner or "model" not in inner:
            raise OptionError(f"CropAround needs 'target' and 'model' images; got {env.observation_space}")
        if isinstance(size, (str, bytes)) or not isinstance(size, Sequence) or len(size) != 2:
            raise OptionError(f"size must be (width, height) in pixels, got {size!r}")
        self.size = (whole(size[0], "crop width", 1), whole(size[1], "crop height", 1))
        if max(self.size) > _MAX_CROP:
            raise OptionError(f"a crop of {self.size[0]}x{self.size[1]} is beyond {_MAX_CROP} pixels a side: the "
                              "silhouettes are 160x120 at most")
        self.margin = _check_number("margin", margin, positive=False)
        if not 0 <= self.margin <= _MAX_MARGIN:
            raise OptionError(f"margin is a share of the box's size on each side, from 0 to {_MAX_MARGIN}, got "
                              f"{margin!r}")
        shape = inner["model"].shape
        assert shape is not None
        width, height = self.size
        self.observation_space = spaces.Dict({**inner, "target": _image_box((shape[0], height, width)),
                                              "model": _image_box((shape[0], height, width))})
        self._boxes = np.zeros((shape[0], 4), dtype=np.int64)

    def box(self, union: np.ndarray) -> tuple[int, int, int, int]:
        """The crop box ``(x0, y0, x1, y1)`` (end exclusive) of one camera's union of silhouettes ``(H, W)``."""
        rows, cols = np.flatnonzero(union.any(axis=1)), np.flatnonzero(union.any(axis=0))
        if rows.size == 0:
            return 0, 0, union.shape[1], union.shape[0]
        w, h = (cols[-1] + 1 - cols[0]) * (1 + 2 * self.margin), (rows[-1] + 1 - rows[0]) * (1 + 2 * self.margin)
        aspect = self.size[0] / self.size[1]
        w, h = max(w, h * aspect), max(h, w / aspect)
        cx, cy = (cols[0] + cols[-1] + 1) / 2, (rows[0] + rows[-1] + 1) / 2
        x0, y0 = round(cx - w / 2), round(cy - h / 2)
        return x0, y0, x0 + max(1, round(w)), y0 + max(1, round(h))

    def observation(self, observation: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        target, model = observation["target"], observation["model"]
        n_cam, height, width = target.shape
        out = np.empty((2, n_cam, self.size[1], self.size[0]), dtype=np.uint8)
        for c in range(n_cam):
            x0, y0, x1, y1 = self._boxes[c] = self.box((target[c] | model[c]) != 0)
            pad = (max(0, -y0), max(0, y1 - height), max(0, -x0), max(0, x1 - width))
            pair = np.stack([target[c], model[c]])
            if any(pad):
                pair = np.pad(pair, ((0, 0), pad[:2], pad[2:]))
            crop = pair[:, y0 + pad[0]:y1 + pad[0], x0 + pad[2]:x1 + pad[2]]
            out[:, c] = _binarise(_resize(crop, self.size))
        return {**observation, "target": out[0], "model": out[1]}

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        obs, info = super().reset(seed=seed, options=options)
        return obs, {**info, "crop_boxes": self._boxes.copy()}

    def step(self, action: Any):
        obs, reward, terminated, truncated, info = super().step(action)
        return obs, reward, terminated, truncated, {**info, "crop_boxes": self._boxes.copy()}


class Downsample(gym.ObservationWrapper, RecordConstructorArgs):
    """The images shrunk by ``factor`` with OpenCV's area interpolation, kept binary.

    Applies to ``target`` and ``model`` (a pixel is on where at least half the pixels it covers are) and to a
    :class:`DifferenceImage`'s ``difference`` (model only, or target only, where at least half its pixels
    are so and the other half is not); other keys are unchanged. **Observation**: those images become
    ``Box(0, 255, (n_cameras, H // factor, W // factor), uint8)``; where ``factor`` does not divide the
    image, the area interpolation spreads the remainder.
    """

    IMAGES = ("target", "model", "difference")

    def __init__(self, env: gym.Env, factor: int = 2):
        RecordConstructorArgs.__init__(self, factor=factor)
        gym.ObservationWrapper.__init__(self, env)
        inner = _dict_space(env, self.IMAGES, "Downsample")
        self.factor = whole(factor, "factor", 1)
        self.keys = [k for k in self.IMAGES if k in inner]
        shape = inner[self.keys[0]].shape
        assert shape is not None
        n_cam, height, width = shape
        self.size = (width // self.factor, height // self.factor)
        if min(self.size) < 1:
            raise OptionError(f"factor {factor} shrinks the {width}x{height} images to nothing")
        self.observation_space = spaces.Dict({**inner, **{k: _image_box((n_cam, self.size[1], self.size[0]))
                                                          for k in self.keys}})

    def observation(self, observation: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        out = dict(observation)
        for key in self.keys:
            image = observation[key]
            if key == "difference":
                codes = DIFFERENCE_CODES
                masks = np.concatenate([image == codes["model_only"], image == codes["target_only"]])
                model_only, target_only = np.split(_resize(masks.view(np.uint8) * np.uint8(255), self.size) >= _ON, 2)
                out[key] = np.select([model_only & ~target_only, target_only & ~model_only],
                                     [codes["model_only"], codes["target_only"]], codes["agree"]).astype(np.uint8)
            else:
                out[key] = _binarise(_resize(image, self.size))
        return out


class Curriculum(gym.Wrapper, RecordConstructorArgs):
    """Levels of reset options (motion ``speed``, start noise ``init_noise``) raised as the returns grow.

    ``levels`` is a list of mappings of :data:`CURRICULUM_OPTIONS`, e.g. ``[{"speed": 0.25, "init_noise": 0},
    {"speed": 0.5, "init_noise": 1}, {"speed": 1, "init_noise": 2}]``. Episodes start at level 0; every
    reset passes the current level's options to the env (under the caller's own ``options``, which win;
    the env keeps them as its settings). When the mean return of the last ``window`` episodes played at
    the current level reaches ``promote_at``, the next episode starts at the next level, and the returns
    are counted afresh; the last level is kept. An episode ends at termination or truncation, or when
    ``reset()`` cuts it short (a ``TimeLimit`` outside this wrapper), with the return it reached.
    ``info["curriculum_level"]`` is the level the episode is played at. Each copy of the env (in a vector
    env, each worker) keeps its own curriculum. Spaces and rewards are the env's.
    """

    def __init__(self, env: gym.Env, levels: Sequence[Mapping[str, float]], promote_at: float, window: int = 10):
        RecordConstructorArgs.__init__(self, levels=levels, promote_at=promote_at, window=window)
        gym.Wrapper.__init__(self, env)
        if isinstance(levels, (str, bytes, Mapping)) or not isinstance(levels, Sequence) or not levels:
            raise OptionError(f"curriculum levels must be a non-empty list of mappings of {CURRICULUM_OPTIONS}, got "
                              f"{levels!r:.80}")
        self.levels: list[dict[str, float]] = []
        for i, level in enumerate(levels):
            if not isinstance(level, Mapping) or not set(level) <= set(CURRICULUM_OPTIONS):
                raise OptionError(f"curriculum level {i} must be a mapping of some of {CURRICULUM_OPTIONS}, got "
                                  f"{level!r:.80}")
            checked = {k: _check_number(f"curriculum level {i}: {k}", v, positive=False) for k, v in level.items()}
            try:  # the checks a reset would meet, now: a worker failing mid-training cannot say why
                RunConfig().replace(**checked)
            except OptionError as exc:
                raise OptionError(f"curriculum level {i}: {exc}") from None
            self.levels.append(checked)
        self.promote_at = _check_number("promote_at", promote_at, positive=False)
        self.window = whole(window, "window", 1)
        self.level = 0
        self.returns: deque[float] = deque(maxlen=self.window)  # of the last episodes at the current level
        self._return = 0.0
        self._steps = 0

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        if self._steps:
            self._end_episode()
        obs, info = self.env.reset(seed=seed, options={**self.levels[self.level], **(options or {})})
        self._return, self._steps = 0.0, 0
        return obs, {**info, "curriculum_level": self.level}

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        info = {**info, "curriculum_level": self.level}
        self._return += float(reward)
        self._steps += 1
        if terminated or truncated:
            self._end_episode()
        return obs, reward, terminated, truncated, info

    def _end_episode(self) -> None:
        self.returns.append(self._return)
        self._return, self._steps = 0.0, 0
        if len(self.returns) == self.window and float(np.mean(self.returns)) >= self.promote_at \
                and self.level < len(self.levels) - 1:
            self.level += 1
            self.returns.clear()


class NewMotion(gym.Wrapper, RecordConstructorArgs):
    """A new motion every episode: each reset passes the env a fresh run ``seed`` (reset option ``seed``),
    drawn from this wrapper's generator, so a ``random`` sequence plays a new trajectory (and new noise)
    each time instead of the one its settings fix. ``reset(seed=s)`` seeds the generator, so a seeded
    sequence of episodes repeats. A caller's own ``options["seed"]`` wins. Spaces and rewards are the env's.
    """

    def __init__(self, env: gym.Env):
        RecordConstructorArgs.__init__(self)
        gym.Wrapper.__init__(self, env)
        self._motions = np.random.default_rng()

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        if seed is not None:
            self._motions = np.random.default_rng(seed)
        motion = int(self._motions.integers(2**31 - 1))
        return self.env.reset(seed=seed, options={"seed": motion, **(options or {})})


def make_training_env(scene: str = "hand", *, max_steps: float = 3.0, image: str = "full", downsample: int = 1,
                      discrete: bool = False, curriculum: Sequence[Mapping[str, float]] | None = None,
                      promote_at: float = 0.0, window: int = 10, max_episode_steps: int | None = None,
                      new_motion: bool = False, **settings: Any) -> gym.Env:
    """The standard stack for training a policy on silhouette tracking.

    ``SilhouetteTrackingEnv(scene=scene, **settings)`` (``settings``: the env's, i.e. RunConfig's fields,
    ``max_steps_per_frame``, ``render_mode``, ...) -> :class:`NormalizedPose` -> the image variant
    (``image``: ``"full"`` the env's silhouettes, ``"difference"`` :class:`DifferenceImage` in their place,
    ``"crop"`` :class:`CropAround` at its defaults) -> :class:`Downsample` by ``downsample`` (if above 1) ->
    :class:`StepActions` with ``max_steps``, or :class:`DiscreteMoves` if ``discrete`` (``max_steps`` unused)
    -> :class:`Curriculum` over ``curriculum`` levels with ``promote_at`` and ``window`` (if given; the
    default ``promote_at`` 0 promotes once the policy does better than waiting: an agent that always waits
    earns exactly 0) -> gymnasium's ``TimeLimit`` at ``max_episode_steps`` (if given). With
    ``new_motion``, :class:`NewMotion` sits right on the env: every episode plays a new ``random`` motion
    (the way to train on more than one trajectory).

    Every argument is plain data (JSON): save them and ``make_training_env(**saved)`` builds the same env.
    The env is built here, not through ``gymnasium.make``, so it carries no registered ``TimeLimit`` of its
    own; through the registered RL ids ``gymnasium.make`` adds theirs (15,000 steps) outside the stack.
    Renderers are made when the env is, so in vector-env workers each worker makes its own.
    """
    if image not in IMAGE_VARIANTS:
        raise OptionError(f"image must be one of {IMAGE_VARIANTS}, got {image!r}")
    _check_number("max_steps", max_steps)  # checked here as well, before the work of building the env
    downsample = whole(downsample, "downsample", 1)
    if not is_flag(discrete):
        raise OptionError(f"discrete must be true or false, got {discrete!r}")
    if max_episode_steps is not None:
        max_episode_steps = whole(max_episode_steps, "max_episode_steps", 1)
    if not is_flag(new_motion):
        raise OptionError(f"new_motion must be true or false, got {new_motion!r}")
    env: gym.Env = SilhouetteTrackingEnv(scene=scene, **settings)
    if new_motion:
        env = NewMotion(env)
    env = NormalizedPose(env)
    if image == "difference":
        env = DifferenceImage(env)
    elif image == "crop":
        env = CropAround(env)
    if downsample > 1:
        env = Downsample(env, downsample)
    env = DiscreteMoves(env) if discrete else StepActions(env, max_steps)
    if curriculum is not None:
        env = Curriculum(env, curriculum, promote_at, window)
    if max_episode_steps is not None:
        env = TimeLimit(env, max_episode_steps)
    return env
