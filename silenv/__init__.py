"""silenv: model-based tracking of articulated objects (hand, body) from binary silhouettes.

``load_scene`` -> ``make_renderer`` -> ``make_sequence`` -> ``Tracker(...).run(sequence)``; or the
Gymnasium environments ``silenv/HandTracking-v0`` and ``silenv/BodyTracking-v0``, registered on import.
"""

import os
import sys

if sys.platform.startswith("linux") and not os.environ.get("DISPLAY"):
    os.environ.setdefault("MUJOCO_GL", "egl")  # must precede the first `import mujoco`

from gymnasium.envs.registration import register as _register  # noqa: E402
from gymnasium.envs.registration import registry as _registry  # noqa: E402

from silenv.cameras import CalibrationError, Camera, CameraRig  # noqa: E402
from silenv.objective import BudgetExhausted, Objective  # noqa: E402
from silenv.pose_space import PoseError, PoseSpace  # noqa: E402
from silenv.rendering import Renderer, available_backends, make_renderer  # noqa: E402
from silenv.scene import Scene, SceneError, available_scenes, load_scene  # noqa: E402
from silenv.sequences import Sequence, SyntheticSequence, available_sequences, make_sequence  # noqa: E402
from silenv.session import TrackingSession  # noqa: E402
from silenv.tracker import Tracker, TrackingResult  # noqa: E402

__version__ = "0.1.0"

for _id, _scene in (("silenv/HandTracking-v0", "hand"), ("silenv/BodyTracking-v0", "body")):
    if _id not in _registry:
        _register(id=_id, entry_point="silenv.env:SilhouetteTrackingEnv", kwargs={"scene": _scene})

__all__ = [
    "BudgetExhausted", "CalibrationError", "Camera", "CameraRig", "Objective", "PoseError", "PoseSpace", "Renderer",
    "Scene", "SceneError", "Sequence", "SyntheticSequence", "Tracker", "TrackingResult", "TrackingSession",
    "available_backends", "available_scenes", "available_sequences", "load_scene", "make_renderer", "make_sequence",
]
