import itertools
import sys

import gymnasium as gym
import imageio_ffmpeg
import numpy as np
import pytest
from doors import assert_same_through_both_doors
from gymnasium.utils.env_checker import check_env
from gymnasium.wrappers import RecordVideo
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import silenv
from silenv.learning.env import SilhouetteTrackingEnv
from silenv.learning.policies import OptimizerPolicy
from silenv.tracking.frame_differences import FrameDifferences
from silenv.tracking.loop import ConstantVelocity, FrameHook
from silenv.tracking.recovery import LossRecovery

SMALL = {"resolution": (80, 60), "frames": 6}


def make(**kw):
    return SilhouetteTrackingEnv(**{**SMALL, **kw})


@pytest.mark.filterwarnings("ignore:.*symmetric and normalized.*")  # actions are in DOF units by design
@pytest.mark.parametrize("env_id, cameras", [("silenv/HandTracking-v0", 2), ("silenv/BodyTracking-v0", 1)])
def test_gymnasium_and_sb3_checkers_pass(env_id, cameras, monkeypatch):
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")  # the checker opens every render mode, "human" too
    env = gym.make(env_id, cameras=cameras, render_mode="rgb_array", noise="low", **SMALL)
    check_env(env.unwrapped, skip_render_check=False)
    sb3_check_env(gym.make(env_id, cameras=cameras, **SMALL).unwrapped, warn=False)


def test_registered_ids_take_make_kwargs():
    env = gym.make("silenv/HandTracking-v0", cameras=3, sequence="abduction", renders_per_frame=20, frames=4)
    obs, info = env.reset(seed=0)
    assert obs["target"].shape == (3, 60, 80) and obs["target"].dtype == np.uint8
    assert set(np.unique(obs["target"])) <= {0, 255}
    assert obs["pose"].shape == (21,) and obs["budget_left"].shape == (1,)
    assert env.unwrapped.scene.name == "hand" and env.unwrapped.renders_per_frame == 20
    body = gym.make("silenv/BodyTracking-v0", sequence="walk", frames=3)
    assert body.action_space.shape == (28,)


def test_action_space_is_dof_increments_bounded_by_span():
    env = make()
    space = env.scene.pose_space
    np.testing.assert_allclose(env.action_space.high, space.span.astype(np.float32))
    env.reset(seed=0)
    big = np.zeros(space.n_dof)
    big[space.index("index_flex1")] = 10.0  # far more than the span: the pose stops at the bound
    *_, info = env.step(big)
    assert info["pose"][space.index("index_flex1")] == space.upper[space.index("index_flex1")]


def test_bad_actions_are_refused():
    env = make()
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"action must be 21 DOF increments, shape \(21,\); got \(20,\)"):
        env.step(np.zeros(20))
    bad = np.zeros(21)
    bad[4] = np.nan
    with pytest.raises(ValueError, match="NaN or infinity at DOF 'root_ry'"):
        env.step(bad)


def test_reset_is_deterministic_with_a_seed():
    def first_steps(seed):
        env = make(noise="medium", init_noise=2.0)
        env.action_space.seed(5)
        obs, info = env.reset(seed=seed)
        out = [obs["target"], obs["model"], info["pose"]]
        for _ in range(3):
            obs, r, *_ = env.step(env.action_space.sample() * 0.01)
            out += [obs["model"], np.array([r])]
        return out

    a = first_steps(11)
    b = first_steps(11)
    c = first_steps(12)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)
    assert not all(np.array_equal(x, y) for x, y in zip(a[:3], c[:3], strict=True))


def _step_to(env, pose, info):
    return env.step(pose - info["pose"])


def test_the_budget_clock_advances_frames_exactly():
    env = make(renders_per_frame=5)
    space = env.scene.pose_space
    obs, info = env.reset(seed=0)
    assert info["renders_used"] == 1 and info["frame"] == 0  # the initial pose
    poses = [space.default.copy() for _ in range(9)]
    for k, p in enumerate(poses):
        p[space.index("index_flex1")] = np.radians(2 * (k + 1))
    for p in poses[:3]:
        obs, r, term, trunc, info = _step_to(env, p, info)
        assert info["frame"] == 0
    assert info["renders_used"] == 4 and obs["budget_left"][0] == pytest.approx(0.2)
    obs, r, term, trunc, info = _step_to(env, poses[3], info)  # the fifth render ends frame 0
    assert info["frame"] == 1 and info["renders_used"] == 0 and obs["budget_left"][0] == 1.0
    best = env.session.records[0].pose
    np.testing.assert_array_equal(info["pose"], best)  # the frame's best pose is carried in
    assert env.session.records[0].renders == 5


def test_revisits_are_free_and_cannot_stall_an_episode():
    env = make(renders_per_frame=5, max_steps_per_frame=12)
    space = env.scene.pose_space
    obs, info = env.reset(seed=0)
    here = info["pose"].copy()
    there = here.copy()
    there[space.index("middle_abd")] += np.radians(3)
    for k in range(10):  # back and forth: one new pose only
        obs, r, term, trunc, info = _step_to(env, there if k % 2 == 0 else here, info)
    assert info["frame"] == 0 and info["renders_used"] == 2
    obs, r, term, trunc, info = _step_to(env, there, info)
    obs, r, term, trunc, info = _step_to(env, here, info)  # step 12: the step guard moves the frame on
    assert info["frame"] == 1


def test_a_zero_action_waits_for_the_next_frame():
    env = make()
    obs, info = env.reset(seed=0)
    obs, r, term, trunc, info = env.step(np.zeros(21))
    assert info["frame"] == 1 and r == 0.0 and env.session.records[0].renders == 1


def test_reward_is_the_decrease_of_the_error_and_info_has_the_truth():
    env = make(sequence="flexion", init_noise=3.0)
    space = env.scene.pose_space
    obs, info = env.reset(seed=2)
    assert info["error"] > 0
    truth = info["true_pose"]
    before = info["error"]
    obs, r, term, trunc, info = _step_to(env, truth, info)
    assert info["error"] == 0.0 and r == pytest.approx(before)
    assert info["iou"] == 1.0 and info["pixel_error"] == 0
    np.testing.assert_allclose(info["dof_error"], np.abs(space.difference(info["pose"], info["true_pose"])))


def test_episode_is_truncated_after_the_last_frame():
    env = make(frames=3)
    obs, info = env.reset(seed=0)
    flags = [env.step(np.zeros(21))[3] for _ in range(3)]
    assert flags == [False, False, True]
    with pytest.raises(RuntimeError, match="call reset"):
        env.step(np.zeros(21))


def test_rgb_render_shows_input_model_and_overlay_per_camera():
    env = make(cameras=2, render_mode="rgb_array", render_scale=2, init_noise=3.0)
    env.reset(seed=0)
    img = env.render()
    view = env.unwrapped._view
    assert img.dtype == np.uint8 and img.shape == view.shape
    for camera in range(2):
        target = img[view.cell(camera, "input")]
        assert target.shape == (120, 160, 3)  # the silhouettes magnified twice
        np.testing.assert_array_equal(target[::2, ::2, 0] > 0, env.session.objective.target[camera])
    overlay = img[view.cell(0, "overlay")]
    colours = {tuple(c) for c in overlay.reshape(-1, 3)}
    assert {(255, 255, 255), (0, 0, 0)} < colours and len(colours) >= 3  # overlap, plus input-only / model-only


def test_sequence_objects_and_their_renderer():
    renderer = silenv.make_renderer(silenv.load_scene("body", cameras=2), "raycast", (80, 60))
    seq = silenv.make_sequence("arms-cross", renderer, frames=3)
    env = SilhouetteTrackingEnv(sequence=seq)
    assert env.scene.name == "body" and env.world is renderer
    assert env.scene is not renderer.scene and env.scene.model is not renderer.scene.model  # the model: its own
    other = silenv.make_renderer(silenv.load_scene("body", cameras=1), "raycast", (80, 60))
    with pytest.raises(ValueError, match=r"targets have shape \(2, 60, 80\) but the model renders \(1, 60, 80\)"):
        SilhouetteTrackingEnv(sequence=seq, renderer=other)


def test_realtime_clock_advances_on_wall_time():
    now = [0.0]  # a wall clock of the test's own: the machine's speed cannot race it
    env = make(realtime_hz=1000.0, frames=5, clock=lambda: now[0], sleep=lambda s: now.__setitem__(0, now[0] + s))
    obs, info = env.reset(seed=0)
    now[0] += 0.0025  # two and a half frames of 1 ms pass
    obs, r, term, trunc, info = env.step(np.full(21, 1e-3))
    assert info["frame"] == 2 and info["renders_left"] is None


def test_vector_envs_build_their_renderers_in_the_workers():
    envs = gym.make_vec("silenv/HandTracking-v0", num_envs=2, vectorization_mode="async", frames=3,
                        vector_kwargs={"context": "spawn"})
    try:
        obs, info = envs.reset(seed=0)
        assert obs["model"].shape == (2, 1, 60, 80)
        obs, *_ = envs.step(np.zeros((2, 21), dtype=np.float32))
        assert list(obs["budget_left"][:, 0]) == [1.0, 1.0]
    finally:
        envs.close()


@pytest.mark.parametrize("optimizer, options, hooks", [
    ("hierarchical-greedy", {}, ()),
    ("hierarchical-greedy", {}, (ConstantVelocity(0.8),)),
    ("pso", {"particles": 8}, ()),
    ("pso", {}, ()),
    ("cma-es", {}, ()),
], ids=["greedy", "greedy-with-motion-prior", "pso-8", "pso-16", "cma-es"])
def test_a_search_through_env_step_equals_the_tracker(optimizer, options, hooks):
    """Both doors drive one FrameSearch, so they visit the same poses: by construction, checked here.

    Stateful optimisers (a swarm's random stream) notice whether the batch that spent a frame's last
    render was told, so this also checks that the env door tells it, as the Tracker does."""
    env = make(cameras=2, sequence="flexion", frames=8, init_noise=2.0, renders_per_frame=64)
    _through_both_doors(env, optimizer, hooks, hooks, **options)


def _through_both_doors(env, optimizer, env_hooks, tracker_hooks, **options) -> None:
    """Search ``env``'s sequence through env.step and through the Tracker (64 renders per frame and what hooks
    grant, seed 5): the same poses and renders in every frame."""
    policy = OptimizerPolicy(env, optimizer, seed=5, hooks=env_hooks, **options)
    tracker = silenv.Tracker(env.renderer, optimizer, renders_per_frame=64, error="xor", seed=5,
                             hooks=tracker_hooks, **options)
    assert_same_through_both_doors(env, policy, tracker, None)


@pytest.mark.parametrize("optimizer, hook", [
    ("hierarchical-greedy", "frame-differences"), ("cma-es", "frame-differences"),
    ("hierarchical-greedy", "recovery"), ("hierarchical-greedy", "recovery-guess"),
])
def test_frozen_dofs_and_extra_renders_give_the_same_poses_through_both_doors(optimizer, hook):
    motion = {"sequence": "random", "speed": 4.0} if hook.startswith("recovery") else {"sequence": "abduction"}
    env = make(cameras=2, frames=10, init_noise=2.0, renders_per_frame=64, **motion)
    renderer = env.unwrapped.renderer

    def hooks(calls):
        if hook.startswith("recovery"):  # sensitive enough to act on this sequence
            def guess(target, model, pose):  # rounds that depend on the silhouettes drawn for them
                calls.append(1)
                return pose + renderer.scene.pose_space.steps * (target.mean() - model.mean())

            # a grid of 27 root turns: the first recovery frame's 33 hypotheses fit its 104 renders
            return [LossRecovery(renderer.scene, renderer.rig, extra_renders=40, drop=0.99, patience=1,
                                 grid_deg=(-30.0, 0.0, 30.0), samples=20,
                                 **({"guess": guess, "draw": renderer.render} if hook == "recovery-guess" else {}))]
        return [FrameDifferences(renderer.scene, renderer.rig)]

    env_calls, tracker_calls = [], []
    env_hooks, tracker_hooks = hooks(env_calls), hooks(tracker_calls)
    _through_both_doors(env, optimizer, env_hooks, tracker_hooks)
    assert env_hooks[0].summary() == tracker_hooks[0].summary() and any(env_hooks[0].summary().values())
    if hook == "recovery-guess":  # the guess ran, as often through either door
        assert len(env_calls) == len(tracker_calls) > 0


def test_any_optimizer_drives_the_env():
    env = make(cameras=2, sequence="static", frames=2, init_noise=3.0, renders_per_frame=40)
    for name in ("pso", "cma-es", "nelder-mead"):
        policy = OptimizerPolicy(env, name, **({"particles": 8} if name == "pso" else {}))
        obs, info = env.reset(seed=1)
        start_error, truncated = info["error"], False
        while not truncated:
            obs, r, term, truncated, info = env.step(policy(obs, info))
        assert env.session.records[0].error < start_error
        policy.optimizer.close()


def test_stable_baselines3_trains_on_the_env(tmp_path):
    from stable_baselines3 import PPO

    # SB3 prefers actions in [-1, 1]: the standard wrapper maps them onto DOF increments
    env = gym.wrappers.RescaleAction(make(frames=3, renders_per_frame=8), np.float32(-1), np.float32(1))
    model = PPO("MultiInputPolicy", env, n_steps=16, batch_size=16, n_epochs=1, seed=0, device="cpu")
    before = [p.detach().clone() for p in model.policy.parameters()]
    model.learn(total_timesteps=32)
    assert model.num_timesteps == 32 and len(model.ep_info_buffer) >= 1  # whole episodes ran through the env
    assert any(not (a == b.detach()).all() for a, b in zip(before, model.policy.parameters(), strict=True))
    obs, _ = env.reset(seed=0)
    action, _ = model.predict(obs, deterministic=True)
    assert env.action_space.contains(action.astype(np.float32))
    model.save(tmp_path / "ppo")
    again, _ = PPO.load(tmp_path / "ppo", device="cpu").predict(obs, deterministic=True)
    np.testing.assert_array_equal(action, again)


def test_hooks_hear_every_frame_through_the_env_too():
    class Frames(FrameHook):
        def __init__(self):
            self.seen = []

        def frame_done(self, record):
            self.seen.append(record.frame)

    env = make(cameras=2, sequence="flexion", frames=5)
    hook = Frames()
    policy = OptimizerPolicy(env, "hierarchical-greedy", hooks=[hook])
    obs, info = env.reset(seed=0)
    truncated = False
    while not truncated:
        obs, r, term, truncated, info = env.step(policy(obs, info))
    assert hook.seen == [0, 1, 2, 3, 4]  # the last frame too, though no policy call follows it


def test_the_policy_follows_the_env_s_run_description():
    env = make(cameras=2, sequence="static", frames=2, renders_per_frame=48, optimizer="pso",
               optimizer_options={"particles": 12}, seed=3, motion_prior=0.5)
    policy = OptimizerPolicy(env)
    assert policy.optimizer.name == "pso" and policy.optimizer.options["particles"] == 12
    assert policy.search.seed == 3 and [type(h).__name__ for h in policy.search.hooks] == ["ConstantVelocity"]
    with pytest.raises(silenv.OptionError, match="unknown preset 'nonsense'"):
        make(optimizer="cma-es", preset="nonsense")


def test_realtime_frames_end_on_the_clock_not_on_a_step_count():
    ticks = itertools.count()  # a simulated clock: 0.1 ms per reading
    env = make(realtime_hz=10.0, frames=2, renders_per_frame=5, clock=lambda: next(ticks) * 1e-4,
               sleep=lambda s: None)
    assert env.unwrapped.max_steps_per_frame is None
    obs, info = env.reset(seed=0)
    steps = 0
    while info["frame"] == 0:
        obs, r, term, trunc, info = env.step(np.full(21, 1e-4) * (1 if steps % 2 else -1))
        steps += 1
    assert steps > 4 * 5  # far more steps than the render budget would allow: only the clock ends the frame


def test_human_render_shows_the_view_in_a_window(monkeypatch):
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")  # a window without a screen: the same code as on a desktop
    env = gym.make("silenv/HandTracking-v0", render_mode="human", frames=2, renders_per_frame=5, resolution="80x60")
    env.reset(seed=0)
    viewer = env.unwrapped._viewer
    assert viewer is not None and viewer.is_open  # reset showed the first view
    assert env.render() is None
    import pygame

    assert pygame.display.get_surface().get_size() == env.unwrapped._view.shape[1::-1]
    env.step(env.action_space.sample() * 0.01)
    env.close()
    assert not viewer.is_open


def test_human_render_says_what_is_missing(monkeypatch):
    for name in ("DISPLAY", "WAYLAND_DISPLAY", "SDL_VIDEODRIVER"):
        monkeypatch.delenv(name, raising=False)
    with pytest.raises(silenv.RendererError, match="needs a display.*render_mode='rgb_array'"):
        make(render_mode="human")
    monkeypatch.setitem(sys.modules, "pygame", None)  # as if pygame were not installed
    with pytest.raises(silenv.RendererError, match=r"pip install 'silenv\[viewer\]'"):
        make(render_mode="human")
    with pytest.raises(silenv.OptionError, match="render_mode must be None, 'human' or 'rgb_array'"):
        make(render_mode="ansi")


def test_record_video_writes_at_the_sequence_frame_rate(tmp_path):
    env = gym.make("silenv/HandTracking-v0", render_mode="rgb_array", frames=3, renders_per_frame=4, fps=10.0,
                   resolution="80x60")
    env = RecordVideo(env, str(tmp_path / "videos"), episode_trigger=lambda episode: True, disable_logger=True)
    env.reset(seed=0)
    steps = 1
    truncated = False
    while not truncated:
        _, _, _, truncated, _ = env.step(env.action_space.sample() * 0.01)
        steps += 1
    env.close()
    (video,) = (tmp_path / "videos").glob("*.mp4")
    reader = imageio_ffmpeg.read_frames(str(video))
    meta = next(reader)
    assert meta["fps"] == 10.0 and sum(1 for _ in reader) == steps  # reset and every step: one frame each
