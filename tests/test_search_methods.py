"""The search families of issue 18: annealed particle filters (plain and partitioned), FORTH's PSO (with
re-randomisation, and by levels), the staged search (partitioned beam search, carried CMA-ES, multi-hypothesis
tracking) and the greedy search's ``spend`` preset: each finds a known pose on a small case, is deterministic
with a seed, never exceeds the frame's budget, and runs the same through both doors (the Tracker and env.step)."""

import numpy as np
import pytest
import silenv.optimizers as optimizers
from doors import assert_same_through_both_doors
from silenv.optimizers import OptionError, Problem
from silenv.optimizers.local import CmaState, annealing_weights, cma_search, pattern_search, systematic_resample

import silenv
from silenv.input.sequences import make_sequence
from silenv.learning.env import SilhouetteTrackingEnv
from silenv.learning.policies import OptimizerPolicy
from silenv.tracking.objective import Objective

RES = (80, 60)
FINGERS = [["thumb_abd", "thumb_flex1", "thumb_flex2"], ["index_abd", "index_flex1", "index_flex2"],
           ["middle_abd", "middle_flex1", "middle_flex2"], ["ring_abd", "ring_flex1", "ring_flex2"],
           ["little_abd", "little_flex1", "little_flex2"]]
ROOT = ["root_tx", "root_ty", "root_tz", "root_rx", "root_ry", "root_rz"]

# (name, preset, options, renders per frame): every family of the issue, at small budgets
METHODS = [
    ("annealed-pf", None, {"particles": 50, "polish": 0.3}, 1000),
    ("annealed-pf", "partitioned", {"particles": 50, "polish": 0.3}, 1000),
    ("pso", "forth", {}, 2560),
    ("pso", "forth-hierarchical", {}, 2560),
    ("staged-search", None, {"groups": [ROOT, *FINGERS]}, 2000),
    ("staged-search", None, {"groups": [ROOT, *FINGERS], "hypotheses": 2}, 2000),
    ("hierarchical-greedy", "spend", {}, 300),
]
IDS = ["apf", "apf-partitioned", "pso-forth", "pso-forth-hierarchical", "staged", "staged-2-hypotheses",
       "greedy-spend"]


@pytest.fixture(scope="module")
def hand2():
    return silenv.make_renderer(silenv.load_scene("hand", cameras=2), resolution=RES)


def _static(renderer, frames=2):
    """A still hand and a start 1.5 steps per DOF off its true pose (Gaussian, seeded)."""
    space = renderer.scene.pose_space
    seq = make_sequence("static", renderer, frames=frames)
    start = space.clip(seq.truth(0) + np.random.default_rng(7).normal(0.0, 1.5, space.n_dof) * space.steps)
    return seq, start


@pytest.mark.parametrize("name, preset, options, budget", METHODS, ids=IDS)
def test_each_method_finds_a_known_pose_within_its_budget(hand2, name, preset, options, budget):
    """Every DOF of a still hand 1.5 steps off (248 pixels differ at the start): within two frames each search
    brings the error under 40 % of the start's (measured: 14 to 80 pixels; hidden phalanges stay where they
    started), spending no more than the frame's renders."""
    seq, start = _static(hand2, frames=2)
    obj = Objective(hand2, "xor", None)
    obj.set_target(seq.target(0))
    start_error = obj.evaluate(start)
    tracker = silenv.Tracker(hand2, name, renders_per_frame=budget, preset=preset, seed=3, **options)
    result = tracker.run(seq, start=start)
    assert all(r.renders <= budget for r in result.records)
    assert result.records[-1].error < 0.4 * start_error, (result.records[-1].error, start_error)
    assert result.records[-1].iou > 0.9


def test_the_greedy_and_annealed_searches_land_exactly_on_a_grid_pose(hand2):
    """Two DOFs off by whole steps (the wrist 3 steps, a finger 3 steps): the searches with a greedy descent
    at the end (the greedy spend preset, the annealed particle filter's polish) find the true pose exactly."""
    space = hand2.scene.pose_space
    seq = make_sequence("static", hand2, frames=2)
    start = space.offset({"root_rz": 6, "index_flex1": 12})
    for name, preset, options, budget in (("hierarchical-greedy", "spend", {}, 300),
                                          ("annealed-pf", None, {"particles": 50, "polish": 0.3}, 1000)):
        last = silenv.Tracker(hand2, name, renders_per_frame=budget, preset=preset, seed=3, **options).run(
            seq, start=start).records[-1]
        assert last.error == 0 and last.iou == 1.0, name
        np.testing.assert_allclose(space.difference(last.pose, seq.truth(0)), 0.0, atol=1e-9)


@pytest.mark.parametrize("name, preset, options, budget", METHODS, ids=IDS)
def test_each_method_is_deterministic_with_a_seed(hand2, name, preset, options, budget):
    seq = make_sequence("random", hand2, frames=3, seed=2)
    runs = [silenv.Tracker(hand2, name, renders_per_frame=budget, preset=preset, seed=s, **options).run(
        seq, init_noise=1.0).poses for s in (1, 1, 2)]
    np.testing.assert_array_equal(runs[0], runs[1])
    assert not np.array_equal(runs[0], runs[2])


@pytest.mark.parametrize("name, preset, options, budget", [*METHODS, ("hierarchical-greedy", "chains", {}, 60)],
                         ids=[*IDS, "greedy-chains"])  # (the greedy search draws nothing: no seed to vary above)
def test_each_method_gives_the_same_poses_through_env_step_and_the_tracker(name, preset, options, budget):
    """Both doors drive one FrameSearch (as tests/test_env.py checks for the shipped searches): the same
    renders and poses in every frame, the frame's last, partly told batch included, and the errors by chain that
    the greedy search's ``chains`` preset asks for."""
    # the error both doors minimise is the same measure (the env's default is "normalized"): the staged search's
    # anchor adds pixels per step to it, so unlike the rank-only searches it is not blind to the measure's scale
    env = SilhouetteTrackingEnv(resolution=RES, cameras=2, sequence="flexion", frames=4, init_noise=2.0,
                                renders_per_frame=budget, error="xor")
    policy = OptimizerPolicy(env, name, seed=5, preset=preset, hooks=(), **options)
    tracker = silenv.Tracker(env.renderer, name, renders_per_frame=budget, error="xor", seed=5, preset=preset,
                             **options)
    assert_same_through_both_doors(env, policy, tracker, budget)


def test_annealed_pf_carries_its_particles_between_frames_and_forgets_them_on_setup():
    problem = Problem(-np.ones(3), np.ones(3), np.full(3, 0.05))
    f = lambda X: np.abs(np.atleast_2d(X) - 0.2).sum(axis=1)  # noqa: E731
    opt = optimizers.make("annealed-pf", particles=10, layers=3, polish=0.0)
    opt.setup(problem, 30)
    rng = np.random.default_rng(0)
    for _ in range(2):
        opt.start(np.zeros(3), float(f(np.zeros(3))[0]), rng)
        while (X := opt.ask()) is not None:
            opt.tell(X, f(X))
        assert opt._particles is not None and opt._particles.shape == (10, 3)
    carried = opt._particles.copy()
    opt.start(np.zeros(3), float(f(np.zeros(3))[0]), rng)
    first = opt.ask()
    assert np.abs(first[1:] - 0.0).max() > 0  # the first layer starts from the carried particles, not x0
    assert np.sqrt(((first[1:].mean(axis=0) - carried.mean(axis=0)) ** 2).sum()) < 0.2
    opt.setup(problem, 30)
    assert opt._particles is None


def test_annealing_weights_reach_the_survival_rate():
    errors = np.random.default_rng(0).uniform(0, 500, 200)
    for alpha in (0.2, 0.5, 0.8):
        w = annealing_weights(errors, alpha)
        assert np.isclose(w.sum(), 1.0)
        assert abs(w.sum() ** 2 / (len(w) * (w * w).sum()) - alpha) < 0.01
        assert w[errors.argmin()] == w.max()
    idx = systematic_resample(np.array([0.0, 0.5, 0.5]), 10, np.random.default_rng(1))
    assert set(idx) == {1, 2} and len(idx) == 10


def test_pattern_search_reaches_a_grid_minimum_in_batches():
    problem = Problem(-np.ones(4), np.ones(4), np.full(4, 0.1))
    target = np.array([0.3, -0.5, 0.2, 0.0])
    f = lambda X: np.abs(np.atleast_2d(X) - target).sum(axis=1)  # noqa: E731
    gen = pattern_search(problem, np.zeros(4), float(f(np.zeros(4))[0]), 200)
    best, best_f, asked = None, np.inf, 0
    try:
        X = next(gen)
        while True:
            e = f(X)
            asked += len(X)
            if e.min() < best_f:
                best, best_f = X[int(e.argmin())], float(e.min())
            X = gen.send(e)
    except StopIteration:
        pass
    assert asked <= 200
    np.testing.assert_allclose(best, target, atol=1e-9)


def test_carried_cma_learns_a_valley_and_keeps_its_shape():
    """On an L1 valley along (1, -1) (a parent turning while its child turns back), CMA-ES finds the minimum and
    its covariance, carried to the next call, is stretched along the valley."""
    problem = Problem(-np.ones(2) * 10, np.ones(2) * 10, np.ones(2))
    f = lambda X: 10 * np.abs(np.atleast_2d(X).sum(axis=1)) + np.abs(np.atleast_2d(X)[:, 0] - 3)  # noqa: E731
    state = CmaState(2, 8, 1.0)
    gen = cma_search(problem, np.zeros(2), 800, np.random.default_rng(0), state)
    best_f = np.inf
    try:
        X = next(gen)
        while True:
            e = f(X)
            best_f = min(best_f, float(e.min()))
            X = gen.send(e)
    except StopIteration:
        pass
    assert best_f < 0.5
    w, v = np.linalg.eigh(state.C)
    assert abs(abs(v[:, -1] @ np.array([1, -1]) / np.sqrt(2)) - 1) < 0.1  # the long axis is the valley


def test_staged_search_refuses_bad_stages_and_options():
    with pytest.raises(OptionError, match="a stage is"):
        optimizers.make("staged-search", stages=[["sgd", 0.5]])
    with pytest.raises(OptionError, match="share of the budget"):
        optimizers.make("staged-search", stages=[["cma", 1.5]])
    with pytest.raises(OptionError, match=r"unknown option\(s\) \['beta'\] of stage 'cma'"):
        optimizers.make("staged-search", stages=[["cma", 1.0, {"beta": 1}]])
    with pytest.raises(OptionError, match="unknown DOF"):
        opt = optimizers.make("staged-search", groups=[["no_such_dof"]])
        opt.setup(Problem(-np.ones(2), np.ones(2), np.ones(2), names=("a", "b")), 100)
    with pytest.raises(OptionError, match="survival"):
        optimizers.make("annealed-pf", survival=0.0)
    with pytest.raises(OptionError, match="randomize"):
        optimizers.make("pso", randomize=1.0)
    with pytest.raises(OptionError, match="restart_fraction"):
        optimizers.make("hierarchical-greedy", restart_fraction=0.0)


def test_greedy_budget_preset_spends_what_the_paper_preset_leaves(hand2):
    """The paper's search stops when a sweep lowers nothing; the spend preset restarts from perturbed best
    poses until the frame's renders are spent, and ends no worse."""
    seq, start = _static(hand2, frames=2)
    paper = silenv.Tracker(hand2, "hierarchical-greedy", renders_per_frame=400).run(seq, start=start)
    budget = silenv.Tracker(hand2, "hierarchical-greedy", renders_per_frame=400, preset="spend").run(seq, start=start)
    assert paper.renders.mean() < 400
    assert budget.renders.min() >= 400 - 2 * hand2.scene.pose_space.n_dof
    assert budget.records[-1].error <= paper.records[-1].error


def test_paper_preset_is_unchanged():
    """The options added for the spend preset default to off: the paper preset's options are the ones it had."""
    paper = optimizers.make("hierarchical-greedy", preset="paper")
    assert paper.preset_name == "paper"
    assert {k: paper.options[k] for k in ("step_scale", "probe", "reiterate_levels", "restart", "refine",
                                          "min_step", "momentum")} == {
        "step_scale": 1.0, "probe": "both", "reiterate_levels": True, "restart": True, "refine": False,
        "min_step": 0.125, "momentum": False}
    assert paper.options["restarts"] is False


def test_the_greedy_search_probing_the_chains_at_once_gets_their_errors_through_env_step():
    """OptimizerPolicy gives the ``chains`` preset the errors by chain of the poses its steps reached, so it
    probes the fingers at once through env.step too (the doors test above checks the poses are the Tracker's)."""
    env = SilhouetteTrackingEnv(resolution=RES, cameras=2, sequence="flexion", frames=3, init_noise=2.0,
                                renders_per_frame=60, error="xor")
    policy = OptimizerPolicy(env, "hierarchical-greedy", seed=5, preset="chains", hooks=())
    told = []
    tell = policy.search.tell
    policy.search.tell = lambda poses, errors, split=None: (told.append(split is not None), tell(poses, errors, split))
    obs, info = env.reset(seed=4)
    truncated = False
    while not truncated:
        obs, _, _, truncated, info = env.step(policy(obs, info))
    assert sum(told) > 10 and policy.optimizer._splits
