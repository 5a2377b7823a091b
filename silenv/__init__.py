"""silenv: model-based tracking of articulated objects (hand, body) from binary silhouettes."""

import os
import sys

if sys.platform.startswith("linux") and not os.environ.get("DISPLAY"):
    os.environ.setdefault("MUJOCO_GL", "egl")  # must precede the first `import mujoco`

from silenv.cameras import CalibrationError, Camera, CameraRig  # noqa: E402
from silenv.pose_space import PoseError, PoseSpace  # noqa: E402
from silenv.rendering import Renderer, available_backends, make_renderer  # noqa: E402
from silenv.scene import Scene, SceneError, available_scenes, load_scene  # noqa: E402

__version__ = "0.1.0"

__all__ = [
    "Camera", "CameraRig", "CalibrationError", "PoseError", "PoseSpace", "Renderer", "Scene", "SceneError",
    "available_backends", "available_scenes", "load_scene", "make_renderer",
]
