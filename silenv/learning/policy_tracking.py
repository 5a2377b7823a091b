"""A trained policy as an optimiser: ``--optimizer sb3:PATH`` in ``silenv track``, sweeps and ``build``.

A search optimiser sees only errors (ask/tell); a policy sees the silhouettes and acts through the
env's door. :class:`PolicyTracker` therefore tracks a sequence by playing one episode of the policy's
own training env stack (:func:`silenv.learning.wrappers.make_training_env` with its saved arguments) over the
run's sequence and model renderer, under the run's render budget, and returns the same
:class:`~silenv.tracking.tracker.TrackingResult` the Tracker does: the frame records come from the one budget
clock both doors share, so the figures compare on equal terms.

What is the run's and what is the policy's: the run gives the world (scene, cameras, resolution,
sequence, noise), the model's renderer, the budget, the error measure and the seed; the policy keeps
how it acts and what it sees (step size, image variant, downsampling, discrete moves). Its training
curriculum, motion redraws and episode limit are left out. A run whose observations or actions differ
in shape from the policy's (other cameras or resolution) is refused with both shapes named.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from silenv.core.exceptions import InputError, OptionError
from silenv.input.sequences import TargetSequence
from silenv.learning.evaluation import (
    POLICY_FILES,
    describe_spaces,
    load_policy,
    policy_model_file,
    read_policy_settings,
)
from silenv.learning.wrappers import make_training_env
from silenv.model.scene import load_scene
from silenv.rendering import Renderer
from silenv.tracking.session import FrameRecord
from silenv.tracking.tracker import BaseTracker, RunView

__all__ = ["PolicyTracker", "PREFIX", "is_policy", "policy_folder"]

PREFIX = "sb3:"
# training-env arguments that belong to the run (world, model, budget) or to training only
_NOT_THE_POLICYS = ("cameras", "resolution", "frames", "fps", "speed", "noise", "world_shape", "backend",
                    "backend_options", "model_shape", "sequence", "seed", "start_s", "renders_per_frame", "realtime_hz",
                    "error", "init_noise", "curriculum", "promote_at", "window", "max_episode_steps", "new_motion")


def is_policy(optimizer: str) -> bool:
    """Whether an optimiser setting names a trained policy (``sb3:PATH``)."""
    return isinstance(optimizer, str) and optimizer.startswith(PREFIX)


def policy_folder(optimizer: str) -> str:
    """The folder an ``sb3:FOLDER`` optimiser setting names (empty when it names none)."""
    return optimizer[len(PREFIX):]


def _refuse_other_views(folder: Path, settings: dict[str, Any], seen: RunView) -> None:
    """OptionError, naming both, where the policy ``settings`` describe was trained on another scene than
    ``seen``'s, or (where they record them) other cameras or resolution."""
    scene, cameras, resolution = seen.scene, list(seen.cameras), seen.resolution
    trained_scene = settings["env_kwargs"].get("scene", "hand")
    if trained_scene != scene:
        raise OptionError(f"the policy in {folder} was trained on the {trained_scene!r} scene; this run tracks "
                          f"{scene!r}")
    trained = settings.get("run_settings") or {}
    if trained:
        was = (list(load_scene(trained["scene"], cameras=trained["cameras"]).cameras.names), trained["resolution"])
        if was != (cameras, resolution):
            raise OptionError(f"the policy in {folder} was trained on cameras {was[0]} at {was[1]}; this run has "
                              f"{cameras} at {resolution}: track with the cameras and resolution it was trained on")


class PolicyTracker(BaseTracker):
    """Tracks sequences with the policy saved in a folder by ``silenv train`` (see the module docstring)."""

    what = "a trained policy"
    env_door = "load it and call its predict(obs)"

    @staticmethod
    def split(optimizer: str) -> tuple[str, str]:
        """The policy's folder an ``sb3:FOLDER`` setting names, and nothing after it."""
        return (policy_folder(optimizer) if is_policy(optimizer) else optimizer), ""

    @staticmethod
    def _named_folder(optimizer: str) -> str:
        """The folder ``split`` reads; OptionError where the setting names none."""
        folder = PolicyTracker.split(optimizer)[0]
        if not folder:
            raise OptionError("optimizer 'sb3:' names no policy; give sb3:FOLDER (a folder silenv train wrote)")
        return folder

    @staticmethod
    def inputs(optimizer: str) -> list[Path]:
        """The files the policy is loaded from (``policy.json``, ``model.zip``): a sweep runs a recorded run
        again when they have changed."""
        folder = Path(PolicyTracker._named_folder(optimizer))
        return [folder / name for name in POLICY_FILES]

    @staticmethod
    def check(optimizer: str, seen: RunView | None = None) -> None:
        """OptionError for a setting that names no folder, or a policy trained on another scene, cameras or
        resolution than ``seen``'s; InputError where it holds no policy (``policy.json``) or one that cannot be
        read (:func:`~silenv.learning.evaluation.read_policy_settings`)."""
        folder = PolicyTracker._named_folder(optimizer)
        if not (Path(folder) / "policy.json").is_file():
            raise InputError(f"{folder} holds no trained policy (policy.json); train one with silenv train --out "
                             f"{folder}")
        policy_model_file(folder)
        settings = read_policy_settings(folder)
        if seen is not None:
            _refuse_other_views(Path(folder), settings, seen)

    def __init__(self, renderer: Renderer, optimizer: str, renders_per_frame: int = 150, error: str = "xor",
                 realtime_hz: float | None = None, seed: int = 0):
        super().__init__(renderer, renders_per_frame, error, realtime_hz, seed)
        self.path = Path(self._named_folder(optimizer))
        self.model, self.policy_settings = load_policy(self.path)
        _refuse_other_views(self.path, self.policy_settings, RunView.of(renderer))

    @property
    def name(self) -> str:
        return f"{PREFIX}{self.path}"

    def __repr__(self) -> str:
        return f"PolicyTracker({self.name!r}, {self.policy_settings['algo']})"

    def _env(self, sequence: TargetSequence) -> Any:

        kwargs = {k: v for k, v in self.policy_settings["env_kwargs"].items() if k not in _NOT_THE_POLICYS}
        env = make_training_env(**kwargs, sequence=sequence, renderer=self.renderer,
                                renders_per_frame=self.renders_per_frame, error=self.error,
                                realtime_hz=self.realtime_hz, seed=self.seed)
        if env.observation_space != self.model.observation_space or env.action_space != self.model.action_space:
            raise OptionError(f"the policy in {self.path} was trained with {describe_spaces(self.model)}; this run "
                              f"gives {describe_spaces(env)}: track with the cameras and resolution it was trained on")
        return env

    def _track(self, sequence: TargetSequence, start: np.ndarray, closed: Callable[[FrameRecord], None]) -> None:
        """Play one episode of the policy (deterministic actions) over ``sequence`` from ``start``."""
        env = self._env(sequence)
        env.unwrapped.session.add_listener(closed)
        recurrent = self.policy_settings["algo"] == "recurrentppo"
        try:
            # the run's noise, as the Tracker sees it: the same targets for every optimiser at one seed
            noise_seed = getattr(sequence, "seed", self.seed)
            obs, _ = env.reset(seed=self.seed, options={"initial_pose": start, "noise_seed": noise_seed})
            state: Any = None
            first, done = True, False
            while not done:
                action, state = self.model.predict(obs, state=state, deterministic=True,
                                                   episode_start=np.array([first]) if recurrent else None)
                obs, _, terminated, truncated, _ = env.step(action)
                first, done = False, terminated or truncated
        finally:
            env.close()
