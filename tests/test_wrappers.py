"""The training wrappers (silenv.learning.wrappers), the RL ids, reset options speed/init_noise and vector envs."""

import functools
import json

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces
from gymnasium.utils.env_checker import check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env
from stable_baselines3.common.vec_env import SubprocVecEnv

import silenv
from silenv.learning.env import SilhouetteTrackingEnv
from silenv.learning.wrappers import (
    CropAround,
    Curriculum,
    DifferenceImage,
    DiscreteMoves,
    Downsample,
    NormalizedPose,
    StepActions,
    make_training_env,
)

SMALL = {"cameras": 1, "resolution": "40x30", "frames": 3, "renders_per_frame": 10}
pytestmark = [
    pytest.mark.filterwarnings("ignore:.*is different from the unwrapped version.*"),
    pytest.mark.filterwarnings("ignore:.*minimal resolution for an image is 36x36.*"),
    pytest.mark.filterwarnings("ignore:.*not having a spec.*"),
    pytest.mark.filterwarnings("ignore:.*symmetric and normalized.*"),  # the raw env under observation wrappers
]


def base(**kw):
    return SilhouetteTrackingEnv(**{**SMALL, **kw})


class Images(gym.Env):
    """Given target and model images ``(n_cameras, H, W)``, rolled by ``shift`` (rows, columns) when shown."""

    def __init__(self, target, model):
        self.target, self.model = np.asarray(target, np.uint8), np.asarray(model, np.uint8)
        box = spaces.Box(0, 255, self.target.shape, dtype=np.uint8)
        self.observation_space = spaces.Dict({"target": box, "model": box,
                                              "pose": spaces.Box(-1, 1, (1,), dtype=np.float32)})
        self.action_space = spaces.Box(-1, 1, (1,), dtype=np.float32)
        self.shift = (0, 0)

    def _obs(self):
        roll = functools.partial(np.roll, shift=self.shift, axis=(1, 2))
        return {"target": roll(self.target), "model": roll(self.model), "pose": np.zeros(1, np.float32)}

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return self._obs(), {}

    def step(self, action):
        return self._obs(), 0.0, False, False, {}


def rectangles(shape, *boxes):
    """``(1, H, W)`` uint8 0/255 with the rectangles ``(x0, y0, x1, y1)`` (end exclusive) on."""
    image = np.zeros((1, *shape), np.uint8)
    for x0, y0, x1, y1 in boxes:
        image[0, y0:y1, x0:x1] = 255
    return image


def checked(env):
    check_env(env)
    sb3_check_env(env)
    return env


# --- StepActions ---------------------------------------------------------------------------------------------
def test_step_actions_scale_by_search_steps_and_clip():
    env = checked(StepActions(base(), max_steps=3.0))
    assert env.action_space == spaces.Box(-1, 1, (22,), np.float32)
    space = env.unwrapped.scene.pose_space
    _, info = env.reset(seed=0)
    i = space.index("index_flex1")
    action = np.zeros(22, np.float32)
    action[-1] = -1.0
    action[i] = 1.0
    before = info["pose"]
    _, _, _, _, info = env.step(action)
    expected = before.copy()
    expected[i] += 3.0 * space.steps[i]
    np.testing.assert_allclose(info["pose"], expected, rtol=0, atol=1e-15)
    action[i] = -5.0  # clipped to -1: back where it started
    _, _, _, _, info = env.step(action)
    np.testing.assert_allclose(info["pose"], before, rtol=0, atol=1e-15)
    assert info["frame"] == 0


def test_the_commit_switch_waits_for_the_next_frame():
    env = StepActions(base())
    _, info = env.reset(seed=0)
    action = np.full(22, 0.7, np.float32)  # the increment is ignored when the switch is on
    action[-1] = 0.01
    _, reward, _, _, after = env.step(action)
    assert after["frame"] == 1 and reward == 0.0
    np.testing.assert_array_equal(after["pose"], info["pose"])


def test_a_zero_increment_keeps_the_pose_and_the_frame():
    env = StepActions(base())
    _, info = env.reset(seed=0)
    _, reward, _, _, after = env.step(np.zeros(22, np.float32))  # switch at 0: move by nothing, do not wait
    assert after["frame"] == 0 and after["steps_in_frame"] == 1 and reward == 0.0
    assert after["renders_used"] == info["renders_used"]  # a revisit: no render
    np.testing.assert_allclose(after["pose"], info["pose"], rtol=0, atol=1e-11)


def test_step_actions_refuse_bad_actions():
    env = StepActions(base())
    env.reset(seed=0)
    with pytest.raises(silenv.PoseError, match=r"shape \(22,\); got \(21,\)"):
        env.step(np.zeros(21))
    with pytest.raises(silenv.PoseError, match="NaN or infinity at entry 21"):
        env.step(np.array([0.0] * 21 + [np.nan]))
    with pytest.raises(silenv.OptionError, match="max_steps must be a positive finite number"):
        StepActions(base(), max_steps=0)
    with pytest.raises(silenv.OptionError, match="needs silenv's tracking env"):
        StepActions(Images(np.zeros((1, 4, 4)), np.zeros((1, 4, 4))))


# --- DiscreteMoves -------------------------------------------------------------------------------------------
def test_discrete_moves_step_one_dof_or_wait():
    env = checked(DiscreteMoves(base()))
    assert env.action_space == spaces.Discrete(43)
    space = env.unwrapped.scene.pose_space
    _, info = env.reset(seed=0)
    i = space.index("middle_flex1")
    _, _, _, _, up = env.step(2 * i)
    assert up["pose"][i] == pytest.approx(info["pose"][i] + space.steps[i], abs=1e-15)
    assert np.count_nonzero(up["pose"] != info["pose"]) == 1
    _, _, _, _, down = env.step(np.int64(2 * i + 1))
    assert down["pose"][i] == pytest.approx(info["pose"][i], abs=1e-15) and down["frame"] == 0
    _, _, _, _, waited = env.step(42)
    assert waited["frame"] == 1
    for bad in (43, -1, 1.5):
        with pytest.raises(silenv.PoseError, match="whole number from 0 to 42"):
            env.step(bad)


# --- NormalizedPose ------------------------------------------------------------------------------------------
def test_normalized_pose_maps_the_bounds_to_plus_minus_one():
    env = checked(NormalizedPose(base()))
    assert env.observation_space["pose"] == spaces.Box(-1, 1, (21,), np.float32)
    assert env.observation_space["target"] == env.unwrapped.observation_space["target"]
    space = env.unwrapped.scene.pose_space
    for pose, value in ((space.lower, -1.0), (space.upper, 1.0), ((space.lower + space.upper) / 2, 0.0)):
        obs, info = env.reset(seed=0, options={"initial_pose": pose})
        assert obs["pose"].dtype == np.float32
        np.testing.assert_allclose(obs["pose"], value, atol=1e-6)
    obs, info = env.reset(seed=0)
    np.testing.assert_array_equal(obs["target"], base().reset(seed=0)[0]["target"])


# --- DifferenceImage -----------------------------------------------------------------------------------------
def test_difference_image_codes_model_minus_target():
    target = rectangles((6, 8), (0, 0, 4, 6))
    model = rectangles((6, 8), (2, 0, 6, 6))
    env = DifferenceImage(Images(target, model))
    assert set(env.observation_space) == {"difference", "pose"}
    assert env.observation_space["difference"] == spaces.Box(0, 255, (1, 6, 8), np.uint8)
    obs, _ = env.reset()
    np.testing.assert_array_equal(obs["difference"][0, 0], [255, 255, 0, 0, 127, 127, 0, 0])
    kept = DifferenceImage(Images(target, model), keep_silhouettes=True)
    assert set(kept.observation_space) == {"difference", "pose", "target", "model"}
    np.testing.assert_array_equal(kept.reset()[0]["model"], model)


def test_difference_image_over_the_env_passes_the_checkers():
    env = checked(DifferenceImage(base(init_noise=3.0)))
    obs, _ = env.reset(seed=1)
    inner, _ = base(init_noise=3.0).reset(seed=1)
    assert inner["model"].any() and not np.array_equal(inner["model"], inner["target"])
    expected = np.where(inner["model"] == inner["target"], 0, np.where(inner["model"] > 0, 127, 255))
    np.testing.assert_array_equal(obs["difference"], expected)


# --- CropAround ----------------------------------------------------------------------------------------------
def test_crop_follows_the_union_of_both_silhouettes():
    target = rectangles((60, 80), (20, 10, 30, 20))  # 10x10 at x 20, y 10
    model = rectangles((60, 80), (24, 12, 34, 22))  # union: x 20..34, y 10..22 (14 x 12)
    images = Images(target, model)
    env = CropAround(images, size=(28, 24), margin=0.0)  # twice the union's size
    assert env.observation_space["target"] == spaces.Box(0, 255, (1, 24, 28), np.uint8)
    obs, info = env.reset()
    np.testing.assert_array_equal(info["crop_boxes"], [[20, 10, 34, 22]])
    np.testing.assert_array_equal(obs["target"], rectangles((24, 28), (0, 0, 20, 20)))
    np.testing.assert_array_equal(obs["model"], rectangles((24, 28), (8, 4, 28, 24)))
    images.shift = (5, -7)  # both move: the box moves with them, the crop stays the same
    moved, _, _, _, info = env.step(np.zeros(1))
    np.testing.assert_array_equal(info["crop_boxes"], [[13, 15, 27, 27]])
    np.testing.assert_array_equal(moved["target"], obs["target"])
    np.testing.assert_array_equal(moved["model"], obs["model"])


def test_crop_margin_aspect_and_edges():
    target = rectangles((60, 80), (20, 10, 30, 20))
    obs, info = CropAround(Images(target, target), size=(40, 40), margin=0.5).reset()  # a 20x20 box, scaled x2
    np.testing.assert_array_equal(info["crop_boxes"], [[15, 5, 35, 25]])
    np.testing.assert_array_equal(obs["target"], rectangles((40, 40), (10, 10, 30, 30)))
    _, info = CropAround(Images(target, target), size=(28, 24), margin=0.0).reset()  # widened to 28:24
    x0, y0, x1, y1 = info["crop_boxes"][0]
    assert (y0, y1) == (10, 20) and abs((x1 - x0) / (y1 - y0) - 28 / 24) < 0.05 and x0 + x1 == 50
    corner = CropAround(Images(rectangles((30, 40), (0, 0, 6, 4)), np.zeros((1, 30, 40))), size=(16, 16),
                        margin=0.5)
    obs, info = corner.reset()  # the box leaves the image: background there
    assert info["crop_boxes"][0][:2].tolist() == [-3, -4] and obs["target"][0, 0, 0] == 0
    assert obs["target"][0, 8, 8] == 255
    empty = CropAround(Images(np.zeros((1, 30, 40)), np.zeros((1, 30, 40))), size=(20, 15))
    obs, info = empty.reset()
    np.testing.assert_array_equal(info["crop_boxes"], [[0, 0, 40, 30]])
    with pytest.raises(silenv.OptionError, match="size must be"):
        CropAround(Images(target, target), size=48)


def test_crop_over_the_env_contains_both_silhouettes():
    env = checked(CropAround(base(cameras=2, init_noise=2.0), size=(36, 36)))
    obs, info = env.reset(seed=3)
    assert obs["target"].shape == obs["model"].shape == (2, 36, 36)
    inner, _ = base(cameras=2, init_noise=2.0).reset(seed=3)
    for c, (x0, y0, x1, y1) in enumerate(info["crop_boxes"]):
        union = np.argwhere((inner["target"][c] | inner["model"][c]) > 0)
        assert (union.min(0) >= [y0, x0]).all() and (union.max(0) < [y1, x1]).all()
        assert obs["target"][c].any() and obs["model"][c].any()


# --- Downsample ----------------------------------------------------------------------------------------------
def test_downsample_halves_and_keeps_images_binary():
    env = checked(Downsample(base(), factor=2))
    assert env.observation_space["target"] == spaces.Box(0, 255, (1, 15, 20), np.uint8)
    obs, _ = env.reset(seed=0)
    assert obs["model"].shape == (1, 15, 20) and set(np.unique(obs["model"])) <= {0, 255}
    # a block is on where at least half of it is
    half = rectangles((4, 4), (0, 0, 1, 2), (2, 2, 3, 3))  # block (0, 0): 2 of 4 on; block (1, 1): 1 of 4
    obs, _ = Downsample(Images(half, half)).reset()
    np.testing.assert_array_equal(obs["target"][0], [[255, 0], [0, 0]])
    with pytest.raises(silenv.OptionError, match="shrinks the 4x4 images to nothing"):
        Downsample(Images(half, half), factor=5)


def test_downsample_keeps_the_difference_coding():
    target = rectangles((2, 8), (2, 0, 4, 2), (4, 0, 5, 2), (7, 0, 8, 1))
    model = rectangles((2, 8), (0, 0, 1, 2), (2, 0, 4, 2), (5, 0, 6, 2), (6, 0, 8, 2))
    # 2x2 blocks: half model only -> model only; both on -> agree; half each way -> agree; 3 of 4 model only
    env = Downsample(DifferenceImage(Images(target, model)))
    assert env.observation_space["difference"] == spaces.Box(0, 255, (1, 1, 4), np.uint8)
    obs, _ = env.reset()
    np.testing.assert_array_equal(obs["difference"][0, 0], [127, 0, 0, 127])


# --- Curriculum ----------------------------------------------------------------------------------------------
class Returns(gym.Env):
    """One-step episodes whose rewards come from a list; records the reset options it got."""

    observation_space = spaces.Box(0, 1, (1,), dtype=np.float32)
    action_space = spaces.Discrete(2)

    def __init__(self, rewards, length=1):
        self.rewards, self.length, self.options, self.t = list(rewards), length, [], 0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.options.append(options)
        self.t = 0
        return np.zeros(1, np.float32), {}

    def step(self, action):
        self.t += 1
        return np.zeros(1, np.float32), self.rewards.pop(0), False, self.t >= self.length, {}


LEVELS = [{"speed": 0.25, "init_noise": 0}, {"speed": 0.5, "init_noise": 1}, {"speed": 1, "init_noise": 2}]


def test_curriculum_promotes_when_the_mean_return_reaches_the_threshold():
    inner = Returns([0, 2, 2] + [5, 5] + [0] * 3)
    env = Curriculum(inner, LEVELS, promote_at=1.0, window=3)
    levels = []
    for _ in range(8):
        _, info = env.reset()
        assert info["curriculum_level"] == env.level
        *_, info = env.step(0)
        levels.append(info["curriculum_level"])
    assert levels == [0, 0, 0, 1, 1, 1, 2, 2]  # 0, 2, 2: mean 1.33; then 5, 5, 0 at level 1; the last level is kept
    assert inner.options[3] == {"speed": 0.5, "init_noise": 1.0}
    env.reset(options={"speed": 2.0})  # the caller's options win
    assert inner.options[-1] == {"speed": 2.0, "init_noise": 2.0}


def test_curriculum_counts_an_episode_that_reset_cuts_short():
    env = Curriculum(Returns([1, 1] * 2, length=5), LEVELS, promote_at=2.0, window=2)
    for _ in range(2):
        env.reset()
        env.step(0)
        env.step(0)  # 2 of 5 steps: cut short by the next reset
    env.reset()
    assert env.level == 1 and len(env.returns) == 0


def test_curriculum_refuses_bad_levels():
    for levels, match in (([], "non-empty list"), ([{"sped": 1}], "level 0 must be a mapping"),
                          ([{"speed": "fast"}], "level 0: speed must be a finite number")):
        with pytest.raises(silenv.OptionError, match=match):
            Curriculum(Returns([]), levels, promote_at=0.0)


def test_curriculum_changes_the_env_speed_and_start_noise():
    checked(Curriculum(StepActions(base()), LEVELS, promote_at=0.0))
    env = Curriculum(StepActions(base()), LEVELS, promote_at=-1e9, window=1)
    env.reset(seed=0)
    assert env.unwrapped.config.speed == 0.25 and env.unwrapped.init_noise == 0
    done = False
    while not done:  # an episode that ends promotes (any return reaches -1e9)
        *_, truncated, info = env.step(np.r_[np.zeros(21), 1.0].astype(np.float32))
        done = truncated
    env.reset(seed=0)
    assert env.level == 1 and env.unwrapped.config.speed == 0.5 and env.unwrapped.init_noise == 1


# --- reset options of the env ----------------------------------------------------------------------------------
def test_reset_options_speed_rebuild_the_trajectory_not_the_renderers():
    env = base(frames=5)
    env.reset(seed=0)
    original, renderer, world = env.sequence.trajectory.copy(), env.renderer, env.world
    _, info = env.reset(seed=0, options={"speed": 0.25})
    slow = env.sequence.trajectory
    assert env.config.speed == 0.25 and not np.allclose(slow, original)
    np.testing.assert_allclose(slow[4], original[1], atol=1e-12)  # 4 frames at a quarter of the speed: 1 at full
    assert env.renderer is renderer and env.world is world and env.session.sequence is env.sequence
    env.reset(seed=0)  # kept from then on
    assert env.config.speed == 0.25
    env.reset(seed=0, options={"speed": 1})
    np.testing.assert_array_equal(env.sequence.trajectory, original)


def test_reset_option_init_noise_moves_the_start():
    env = base()
    _, info = env.reset(seed=0)
    np.testing.assert_array_equal(info["pose"], info["true_pose"])
    _, info = env.reset(seed=0, options={"init_noise": 2.0})
    assert not np.allclose(info["pose"], info["true_pose"]) and env.init_noise == 2.0 == env.config.init_noise
    with pytest.raises(silenv.OptionError, match="init_noise' must be at least 0"):
        env.reset(options={"init_noise": -1.0})
    with pytest.raises(silenv.OptionError, match=r"unknown reset option\(s\) \['noise'\]"):
        env.reset(options={"noise": "low"})


def test_reset_option_speed_needs_a_sequence_the_env_built():
    world = silenv.make_renderer(silenv.load_scene("hand", cameras=1), "auto", (40, 30))
    env = SilhouetteTrackingEnv(sequence=silenv.make_sequence("random", world, frames=3))
    with pytest.raises(silenv.OptionError, match="was given a sequence object"):
        env.reset(options={"speed": 0.5})
    env.reset(options={"init_noise": 1.0})


# --- make_training_env, the RL ids, vector envs --------------------------------------------------------------
@pytest.mark.parametrize("kw", [
    {},
    {"image": "difference"},
    {"image": "crop", "downsample": 2},
    {"downsample": 2, "discrete": True},
    {"image": "difference", "downsample": 3, "curriculum": LEVELS, "max_episode_steps": 7},
], ids=["full", "difference", "crop-downsampled", "discrete", "difference-curriculum-limit"])
def test_training_envs_pass_the_checkers(kw):
    env = checked(make_training_env(**kw, **SMALL))
    obs, _ = env.reset(seed=0)
    assert obs["pose"].dtype == np.float32 and env.observation_space.contains(obs)
    image = "difference" if kw.get("image") == "difference" else "target"
    assert obs[image].dtype == np.uint8 and obs[image].ndim == 3


def test_training_env_stack_and_json_round_trip():
    kw = {"image": "crop", "downsample": 2, "curriculum": LEVELS, "promote_at": 0.5, "window": 4,
          "max_episode_steps": 20, "noise": "low", **SMALL}
    env = make_training_env(**kw)
    assert [type(e).__name__ for e in iter_stack(env)] == ["TimeLimit", "Curriculum", "StepActions", "Downsample",
                                                           "CropAround", "NormalizedPose", "SilhouetteTrackingEnv"]
    again = make_training_env(**json.loads(json.dumps(kw)))
    assert again.observation_space == env.observation_space and again.action_space == env.action_space
    a, _ = env.reset(seed=2)
    b, _ = again.reset(seed=2)
    for key in a:
        np.testing.assert_array_equal(a[key], b[key])
    for bad, match in (({"image": "edges"}, "image must be one of"), ({"downsample": 0}, "downsample must be"),
                       ({"discrete": 1}, "discrete must be"), ({"max_steps": -1}, "max_steps must be")):
        with pytest.raises(silenv.OptionError, match=match):
            make_training_env(**bad, **SMALL)


def iter_stack(env):
    while True:
        yield env
        if not isinstance(env, gym.Wrapper):
            return
        env = env.env


def test_registered_episode_bounds_follow_the_defaults():
    default = SilhouetteTrackingEnv()
    frames, per_frame = default.sequence.n_frames, default.renders_per_frame
    assert gym.spec("silenv/HandTracking-v0").max_episode_steps == frames * default.max_steps_per_frame == 60_000
    assert gym.spec("silenv/BodyTracking-v0").max_episode_steps == 60_000
    assert gym.spec("silenv/HandTrackingRL-v0").max_episode_steps == frames * per_frame == 15_000
    body = gym.make("silenv/BodyTrackingRL-v0", discrete=True, render_mode="rgb_array", **SMALL)
    assert body.action_space == spaces.Discrete(57) and body.unwrapped.scene.name == "body"
    body.reset(seed=0)
    assert body.render().ndim == 3


@pytest.mark.parametrize("mode, vector_kwargs", [("sync", {}), ("async", {"context": "spawn"})])
def test_make_vec_steps(mode, vector_kwargs):
    envs = gym.make_vec("silenv/HandTrackingRL-v0", num_envs=2, vectorization_mode=mode, vector_kwargs=vector_kwargs,
                        image="difference", **SMALL)
    try:
        obs, _ = envs.reset(seed=0)
        assert obs["difference"].shape == (2, 1, 30, 40) and obs["pose"].shape == (2, 21)
        envs.action_space.seed(0)
        for _ in range(4):
            obs, reward, terminated, truncated, info = envs.step(envs.action_space.sample())
        assert reward.shape == (2,) and envs.observation_space.contains(obs)
    finally:
        envs.close()


def test_sb3_subproc_vec_env_makes_the_renderers_in_the_workers():
    make = functools.partial(make_training_env, image="crop", curriculum=LEVELS, **SMALL)
    envs = SubprocVecEnv([make] * 2, start_method="forkserver")
    try:
        obs = envs.reset()
        assert obs["target"].shape == (2, 1, 48, 48)
        for _ in range(4):
            obs, reward, done, infos = envs.step(np.stack([envs.action_space.sample() for _ in range(2)]))
        assert reward.shape == (2,) and all("curriculum_level" in info for info in infos)
    finally:
        envs.close()


def test_new_motion_plays_another_random_trajectory_each_episode_and_repeats_with_a_seed():
    env = make_training_env(new_motion=True, sequence="random", **SMALL)
    base = env.unwrapped

    def first_truths(seed=None):
        env.reset(seed=seed)
        return base.sequence.truth(1)

    a, b = first_truths(seed=5), first_truths()
    assert not np.allclose(a, b)  # a new motion at each reset
    np.testing.assert_array_equal(first_truths(seed=5), a)  # a seeded reset repeats the sequence of motions
    renderer = base.renderer
    first_truths()
    assert base.renderer is renderer  # the motion changes, not the renderers
    with pytest.raises(silenv.OptionError, match="new_motion must be true or false"):
        make_training_env(new_motion="yes", **SMALL)
