"""silenv: model-based tracking of articulated objects (hand, body) from binary silhouettes.

``RunConfig`` -> ``build`` -> ``Run.track()``; or by hand ``load_scene`` -> ``make_renderer`` ->
``make_sequence`` -> ``Tracker(...).run(sequence)``; or the Gymnasium environments
``silenv/HandTracking-v0`` and ``silenv/BodyTracking-v0``, and their stacks for reinforcement learning
``silenv/HandTrackingRL-v0`` and ``silenv/BodyTrackingRL-v0`` (:func:`silenv.learning.wrappers.make_training_env`),
registered on import.

The package reads as the data flow, one layer per subpackage, each importing only the layers below it
(checked by import-linter in the test command): ``core`` (errors, checks, limits, threads), ``optimizers``
(ask/tell, knowing nothing of hands or bodies), ``model`` (scenes, pose space, kinematics, cameras),
``rendering``, ``input`` (sequences, recordings, masks, video), ``tracking`` (objective, frame loop,
tracker, run description), ``output`` (run folders, reports), ``learning`` (env, training),
``experiments`` (sweeps, benchmark) and ``cli``.

Importing silenv is cheap and has no effect beyond registering the Gymnasium ids: the names below are
loaded from their modules on first use.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from gymnasium.envs.registration import register as _register
from gymnasium.envs.registration import registry as _registry

from silenv.core.version import __version__ as __version__

# Safety bounds on episode length (gymnasium's TimeLimit; the env itself truncates after its last frame),
# derived from the env's defaults (100 frames of the random sequence, 150 renders per frame): the tracking
# ids never cut an episode at the defaults (100 x max_steps_per_frame 600), the RL ids cut one whose steps
# average more than one render's worth per frame (100 x 150: free revisits beyond that teach nothing).
_TRACKING_MAX_STEPS = 60_000
_RL_MAX_STEPS = 15_000
for _scene, _name in (("hand", "Hand"), ("body", "Body")):
    for _id, _entry, _steps in ((f"silenv/{_name}Tracking-v0", "silenv.learning.env:SilhouetteTrackingEnv",
                                 _TRACKING_MAX_STEPS),
                                (f"silenv/{_name}TrackingRL-v0", "silenv.learning.wrappers:make_training_env",
                                 _RL_MAX_STEPS)):
        if _id not in _registry:
            _register(id=_id, entry_point=_entry, kwargs={"scene": _scene}, max_episode_steps=_steps)

_LAZY = {
    "silenv.core.exceptions": ["SilenvError", "SceneError", "CalibrationError", "PoseError", "OptionError",
                               "InputError", "OutputError", "RendererError", "UsageError", "BudgetExhausted"],
    "silenv.model.cameras": ["Camera", "CameraRig"],
    "silenv.tracking.objective": ["Objective"],
    "silenv.model.pose_space": ["PoseSpace"],
    "silenv.rendering": ["Renderer", "available_backends", "make_renderer"],
    "silenv.model.scene": ["Scene", "available_scenes", "load_scene"],
    "silenv.input.sequences": ["TargetSequence", "SyntheticSequence", "available_sequences", "make_sequence"],
    "silenv.tracking.session": ["TrackingSession"],
    "silenv.tracking.loop": ["FrameSearch", "FrameHook"],
    "silenv.tracking.tracker": ["Tracker", "TrackingResult"],
    "silenv.tracking.config": ["RunConfig"],
    "silenv.tracking.build": ["Run", "build"],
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
    from silenv.core.exceptions import (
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
    from silenv.input.sequences import SyntheticSequence, TargetSequence, available_sequences, make_sequence
    from silenv.model.cameras import Camera, CameraRig
    from silenv.model.pose_space import PoseSpace
    from silenv.model.scene import Scene, available_scenes, load_scene
    from silenv.rendering import Renderer, available_backends, make_renderer
    from silenv.tracking.build import Run, build
    from silenv.tracking.config import RunConfig
    from silenv.tracking.loop import FrameHook, FrameSearch
    from silenv.tracking.objective import Objective
    from silenv.tracking.session import TrackingSession
    from silenv.tracking.tracker import Tracker, TrackingResult
