"""Shared fixtures. Rendering runs headless (MUJOCO_GL=egl unless set); 80x60 keeps the suite fast."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # as silenv.learning sets it; test modules import torch first

import numpy as np  # noqa: E402
import pytest  # noqa: E402
from hypothesis import settings  # noqa: E402

import silenv  # noqa: E402

# Fuzz tests draw new inputs on every run; CI (HYPOTHESIS_PROFILE=ci) draws the same ones each time, so a
# landing is decided by the code and not by luck. Run them with a fresh seed (the default) to search further.
settings.register_profile("ci", derandomize=True)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "default"))

RES = (80, 60)


@pytest.fixture(scope="session")
def hand3():
    return silenv.load_scene("hand", cameras=3)


@pytest.fixture(scope="session")
def body3():
    return silenv.load_scene("body", cameras=3)


@pytest.fixture(scope="session")
def gl_ok():
    """Skip where no OpenGL context can be made (the fast and raycast backends still run there); under the
    README's test command (SILENV_REQUIRE_ALL_RENDERERS=1, which CI runs) that is a failure instead."""
    scene = silenv.load_scene("hand", cameras=1)
    try:
        silenv.make_renderer(scene, "mujoco", RES).render(scene.pose_space.default)
    except silenv.RendererError as exc:
        if os.environ.get("SILENV_REQUIRE_ALL_RENDERERS"):
            pytest.fail(f"the mujoco backend cannot run here and every renderer is required: {exc}")
        pytest.skip(f"no OpenGL context here: {exc}")
    return True


@pytest.fixture
def rng():
    return np.random.default_rng(1234)
