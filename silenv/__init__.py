"""silenv: model-based tracking of articulated objects (hand, body) from binary silhouettes.

``RunConfig`` -> ``build`` -> ``Run.track()``; or by hand ``load_scene`` -> ``make_renderer`` ->
``make_sequence`` -> ``Tracker(...).run(sequence)``; or the Gymnasium environments
``silenv/HandTracking-v0`` and ``silenv/BodyTracking-v0``, and their stacks for reinforcement learning
``silenv/HandTrackingRL-v0`` and ``silenv/BodyTrackingRL-v0`` (:func:`silenv.wrappers.make_training_env`),
registered on import.

Importing silenv is cheap: the names below are loaded from their modules on first use, so that
:mod:`silenv.exceptions` can be imported by any part of the project without cycles.
"""

from __future__ import annotations

import importlib
import os
import sys
from typing import TYPE_CHECKING, Any

if sys.platform.startswith("linux") and not os.environ.get("DISPLAY"):
    os.environ.setdefault("MUJOCO_GL", "egl")  # must precede the first `import mujoco`

from gymnasium.envs.registration import register as _register  # noqa: E402
from gymnasium.envs.registration import registry as _registry  # noqa: E402

__version__ = "0.1.0"

# Safety bounds on episode length (gymnasium's TimeLimit; the env itself truncates after its last frame),
# derived from the env's defaults (100 frames of the random sequence, 150 renders per frame): the tracking
# ids never cut an episode at the defaults (100 x max_steps_per_frame 600), the RL ids cut one whose steps
# average more than one render's worth per frame (100 x 150: free revisits beyond that teach nothing).
_TRACKING_MAX_STEPS = 60_000
_RL_MAX_STEPS = 15_000
for _scene, _name in (("hand", "Hand"), ("body", "Body")):
    for _id, _entry, _steps in ((f"silenv/{_name}Tracking-v0", "silenv.env:SilhouetteTrackingEnv", _TRACKING_MAX_STEPS),
                                (f"silenv/{_name}TrackingRL-v0", "silenv.wrappers:make_training_env", _RL_MAX_STEPS)):
        if _id not in _registry:
            _register(id=_id, entry_point=_entry, kwargs={"scene": _scene}, max_episode_steps=_steps)

_LAZY = {
    "silenv.exceptions": ["SilenvError", "SceneError", "CalibrationError", "PoseError", "OptionError", "InputError",
                          "OutputError", "RendererError", "UsageError", "BudgetExhausted"],
    "silenv.cameras": ["Camera", "CameraRig"],
    "silenv.objective": ["Objective"],
    "silenv.pose_space": ["PoseSpace"],
    "silenv.rendering": ["Renderer", "available_backends", "make_renderer"],
    "silenv.scene": ["Scene", "available_scenes", "load_scene"],
    "silenv.sequences": ["TargetSequence", "SyntheticSequence", "available_sequences", "make_sequence"],
    "silenv.session": ["TrackingSession"],
    "silenv.loop": ["FrameSearch", "FrameHook"],
    "silenv.tracker": ["Tracker", "TrackingResult"],
    "silenv.run": ["RunConfig", "Run", "build"],
}
_WHERE = {name: module for module, names in _LAZY.items() for name in names}
__all__ = [  # the same names as _LAZY (a test checks), written out for tools that read __all__
    "BudgetExhausted", "CalibrationError", "Camera", "CameraRig", "FrameHook", "FrameSearch", "InputError",
    "Objective", "OptionError", "OutputError", "PoseError", "PoseSpace", "Renderer", "RendererError", "Run",
    "RunConfig", "Scene", "SceneError", "SilenvError", "SyntheticSequence", "TargetSequence", "Tracker",
    "TrackingResult", "TrackingSession", "UsageError", "available_backends", "available_scenes",
    "available_sequences", "build", "load_scene", "make_renderer", "make_sequence",
]


def __getattr__(name: str) -> Any:
    module = _WHERE.get(name)
    if module is None:
        try:  # a submodule, as attribute access found it when the package imported everything
            return importlib.import_module(f"silenv.{name}")
        except ModuleNotFoundError:
            raise AttributeError(f"module 'silenv' has no attribute {name!r}") from None
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *__all__})


if TYPE_CHECKING:
    from silenv.cameras import Camera, CameraRig
    from silenv.exceptions import (
        BudgetExhausted,
        CalibrationError,
        InputError,
        OptionError,
        OutputError,
        PoseError,
        RendererError,
        SceneError,
        SilenvError,
        UsageError,
    )
    from silenv.loop import FrameHook, FrameSearch
    from silenv.objective import Objective
    from silenv.pose_space import PoseSpace
    from silenv.rendering import Renderer, available_backends, make_renderer
    from silenv.run import Run, RunConfig, build
    from silenv.scene import Scene, available_scenes, load_scene
    from silenv.sequences import SyntheticSequence, TargetSequence, available_sequences, make_sequence
    from silenv.session import TrackingSession
    from silenv.tracker import Tracker, TrackingResult
