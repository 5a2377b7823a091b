import threading

import numpy as np
import pytest
import silenv.optimizers as optimizers
from silenv.optimizers import OptionError, Problem

from silenv.core.exceptions import UsageError


def quadratic(target):
    return lambda X: ((np.atleast_2d(X) - target) ** 2).sum(axis=1)


def run(opt, problem, f, x0, budget, seed=0):
    """A minimal driver: what the Tracker does, on a plain function."""
    opt.setup(problem, budget)
    opt.start(x0, float(f(x0)[0]), np.random.default_rng(seed))
    asked, used = [], 0
    while used < budget:
        X = opt.ask()
        if X is None:
            break
        X = X[: budget - used]
        used += len(X)
        asked.append(X)
        opt.tell(X, f(X))
    opt.close()
    return np.concatenate(asked) if asked else np.empty((0, problem.n_dof)), used


PROBLEM = Problem(-np.ones(4), np.ones(4), np.full(4, 0.1), levels=[[0, 1], [2, 3]])


def test_registry_lists_every_family():
    assert optimizers.available() == ["annealed-pf", "cma-es", "coordinate-descent", "hierarchical-greedy",
                                      "nelder-mead", "pso", "random-search", "staged-search"]
    with pytest.raises(OptionError,
                       match="unknown optimiser 'sgd'; available: annealed-pf, cma-es, coordinate-descent"):
        optimizers.make("sgd")
    with pytest.raises(OptionError, match=r"unknown option\(s\) \['stepsize'\]"):
        optimizers.make("hierarchical-greedy", stepsize=2)
    with pytest.raises(OptionError, match="unknown preset 'turbo'"):
        optimizers.make("hierarchical-greedy", preset="turbo")
    paper = optimizers.make("hierarchical-greedy", preset="paper")
    assert paper.options == optimizers.make("hierarchical-greedy").options
    greedy = optimizers.describe("hierarchical-greedy")
    assert greedy["presets"] == {"paper": {}, "fast": {"refine": True, "momentum": True, "probe": "first"},
                                 "spend": {"refine": True, "momentum": True, "restarts": True},
                                 "chains": {"parallel_chains": True}}
    assert greedy["options"]["probe"] == "both" and greedy["name"] == "hierarchical-greedy"
    assert optimizers.describe("pso")["options"] == {"particles": 16, "spread": 3.0, "c1": 2.8, "c2": 1.3,
                                                     "randomize": 0.0, "randomize_every": 3, "hierarchical": False}


def test_problem_validates_levels_and_bounds():
    with pytest.raises(ValueError, match="cover every DOF"):
        Problem(np.zeros(3), np.ones(3), np.ones(3), levels=[[0], [1]])
    with pytest.raises(ValueError, match="lower < upper"):
        Problem(np.ones(2), np.ones(2), np.ones(2))
    with pytest.raises(ValueError, match="chains must cover every DOF"):
        Problem(np.zeros(3), np.ones(3), np.ones(3), chains=[[0, 1], [1, 2]])
    plain = Problem(np.zeros(3), np.ones(3), np.ones(3), levels=[[0], [1, 2]])
    assert [c.tolist() for c in plain.chains] == [[0], [1, 2]]  # no chains given: the levels


def test_greedy_reaches_a_grid_minimum_exactly_then_stops():
    target = np.array([0.3, -0.5, 0.2, 0.0])
    opt = optimizers.make("hierarchical-greedy")
    _, used = run(opt, PROBLEM, quadratic(target), np.zeros(4), 1000)
    assert used < 1000  # converged: it stopped asking
    np.testing.assert_allclose(opt.best_x, target, atol=1e-12)


def test_greedy_visits_levels_from_the_root_and_probes_both_ways():
    target = np.array([0.2, 0.0, -0.3, 0.1])
    asked, _ = run(optimizers.make("hierarchical-greedy"), PROBLEM, quadratic(target), np.zeros(4), 1000)
    first_deep = next(i for i, x in enumerate(asked) if np.any(x[2:] != 0))
    assert np.all(asked[:first_deep, 2:] == 0)  # level 1 is untouched until level 0 is done
    # DOF 0 first: +0.1 and -0.1 both probed, then it keeps going up while the error falls
    np.testing.assert_allclose(asked[0], [0.1, 0, 0, 0])
    np.testing.assert_allclose(asked[1], [-0.1, 0, 0, 0])
    np.testing.assert_allclose(asked[2], [0.2, 0, 0, 0])
    np.testing.assert_allclose(asked[3], [0.3, 0, 0, 0])  # worse than 0.2: it stops there
    np.testing.assert_allclose(asked[4], [0.2, 0.1, 0, 0])  # then DOF 1, from where DOF 0 stopped


def test_greedy_refuses_a_budget_below_one_probe_per_dof():
    problem = Problem(-np.ones(21), np.ones(21), np.full(21, 0.1))
    with pytest.raises(OptionError, match="needs a budget of at least 42 renders per frame .* got 30"):
        optimizers.make("hierarchical-greedy").setup(problem, 30)


# a root DOF (chain 0) and three leaf chains of two DOFs each, the leaves' DOFs on levels 1 and 2
CHAINS = Problem(-np.ones(7), np.ones(7), np.full(7, 0.1), levels=[[0], [1, 3, 5], [2, 4, 6]],
                 chains=[[0], [1, 2], [3, 4], [5, 6]], chain_parents=[-1, 0, 0, 0])


def run_by_chain(opt, problem, target, x0, budget, cross=0.0):
    """:func:`run` on a squared distance to ``target`` that a driver splits by chain (columns: the chains, then
    nothing); ``cross`` adds to each leaf chain's column the squared moves of the next leaf chain, an overlap the
    whole error does not have."""
    def split(X):
        sq = (np.atleast_2d(X) - target) ** 2
        E = np.stack([sq[:, c].sum(axis=1) for c in problem.chains] + [np.zeros(len(sq))], axis=1)
        moved = (np.atleast_2d(X) - x0) ** 2
        for c in (1, 2, 3):
            E[:, c] += cross * moved[:, problem.chains[c % 3 + 1]].sum(axis=1)
        return sq.sum(axis=1), E
    opt.setup(problem, budget)
    opt.start(x0, float(split(x0)[0][0]), np.random.default_rng(0))
    asked, used, seen = [], 0, {x0.tobytes()}
    while used < budget:
        X = opt.ask()
        if X is None:
            break
        new = [x.tobytes() not in seen for x in X]  # as the Tracker's cache: a pose seen costs nothing
        X = X[: next((i for i in range(len(X)) if used + sum(new[:i + 1]) > budget), len(X))]
        used += sum(new[: len(X)])
        seen.update(x.tobytes() for x in X)
        asked.append(X)
        f, E = split(X)
        opt.tell(X, f, E if opt.wants_chain_errors else None)
    return np.concatenate(asked), used


def test_parallel_chains_probe_the_leaves_at_once_and_reach_the_minimum_in_fewer_renders():
    target = np.array([0.2, 0.3, -0.2, -0.1, 0.1, 0.0, 0.2])
    paper, chains = optimizers.make("hierarchical-greedy"), optimizers.make("hierarchical-greedy", preset="chains")
    _, paper_used = run_by_chain(paper, CHAINS, target, np.zeros(7), 1000)
    asked, used = run_by_chain(chains, CHAINS, target, np.zeros(7), 1000)
    np.testing.assert_allclose(chains.best_x, target, atol=1e-12)
    np.testing.assert_allclose(paper.best_x, target, atol=1e-12)
    assert used < 0.7 * paper_used, (used, paper_used)
    # the root alone first (up, down, up again, past the target; its level again, both probes seen), then the
    # pose at hand for its split (seen: no render), then level 1's three DOFs together up and together down
    np.testing.assert_allclose(asked[:6, 0], [0.1, -0.1, 0.2, 0.3, 0.3, 0.1])
    np.testing.assert_allclose(asked[6], [0.2, 0, 0, 0, 0, 0, 0])
    np.testing.assert_allclose(asked[7], [0.2, 0.1, 0, 0.1, 0, 0.1, 0])
    np.testing.assert_allclose(asked[8], [0.2, -0.1, 0, -0.1, 0, -0.1, 0])
    # DOF 1 gains up, DOF 3 down, DOF 5 neither (its chain is at its best): they move together in one render,
    # then on together while each chain's pixels fall (DOF 3 is past its best: it stays, DOF 1 goes on alone)
    np.testing.assert_allclose(asked[9], [0.2, 0.1, 0, -0.1, 0, 0, 0])
    np.testing.assert_allclose(asked[10], [0.2, 0.2, 0, -0.2, 0, 0, 0])
    np.testing.assert_allclose(asked[11], [0.2, 0.2, 0, -0.1, 0, 0, 0])


def test_parallel_chains_without_a_split_or_with_an_overlap_probe_one_dof_at_a_time():
    target = np.array([0.2, 0.3, -0.2, -0.1, 0.1, 0.0, 0.2])
    chains = optimizers.make("hierarchical-greedy", preset="chains")
    paper_asked, _ = run(optimizers.make("hierarchical-greedy"), CHAINS, quadratic(target), np.zeros(7), 1000)
    asked, _ = run(chains, CHAINS, quadratic(target), np.zeros(7), 1000)  # a driver that gives no split
    np.testing.assert_allclose(chains.best_x, target, atol=1e-12)
    # the paper's probes, after one ask of the pose at hand for its split (which this driver does not give)
    np.testing.assert_array_equal(np.delete(asked, 6, axis=0), paper_asked)
    # a split whose columns see the other chains' moves (limbs overlapping in the images): the moves together
    # raise the whole error, so the DOFs go one at a time, and the minimum is still reached
    overlapped = optimizers.make("hierarchical-greedy", preset="chains")
    _, overlapped_used = run_by_chain(overlapped, CHAINS, target, np.zeros(7), 1000, cross=-3.0)
    np.testing.assert_allclose(overlapped.best_x, target, atol=1e-12)
    assert overlapped_used > run_by_chain(chains, CHAINS, target, np.zeros(7), 1000)[1]


def test_parallel_chains_cut_short_by_the_budget_ask_what_a_longer_frame_asks_first():
    """The budget ends a frame mid-batch (the driver tells the rows it affords): the search is deterministic, so
    each budget's asks are the first of a larger budget's, and its best error never rises with the budget."""
    target = np.array([0.5, 0.5, -0.5, -0.5, 0.5, 0.5, -0.5])
    full, _ = run_by_chain(optimizers.make("hierarchical-greedy", preset="chains"), CHAINS, target, np.zeros(7), 1000)
    best = []
    for budget in range(14, 40, 5):
        opt = optimizers.make("hierarchical-greedy", preset="chains")
        asked, used = run_by_chain(opt, CHAINS, target, np.zeros(7), budget)
        np.testing.assert_array_equal(asked, full[:len(asked)])
        best.append(opt.best_f)
    assert best == sorted(best, reverse=True) and best[-1] < best[0]


def test_greedy_respects_bounds():
    target = np.array([2.0, 0.0, 0.0, 0.0])  # outside the box: the best is the bound
    opt = optimizers.make("hierarchical-greedy")
    asked, _ = run(opt, PROBLEM, quadratic(target), np.zeros(4), 1000)
    assert np.all(asked <= 1.0) and opt.best_x[0] == pytest.approx(1.0)


@pytest.mark.parametrize("name", ["cma-es", "pso", "random-search", "nelder-mead", "coordinate-descent",
                                  "hierarchical-greedy"])
def test_every_optimizer_improves_and_is_deterministic(name):
    target = np.array([0.35, -0.42, 0.18, -0.27])
    f = quadratic(target)
    first = optimizers.make(name)
    a, _ = run(first, PROBLEM, f, np.zeros(4), 150, seed=7)
    b, _ = run(optimizers.make(name), PROBLEM, f, np.zeros(4), 150, seed=7)
    np.testing.assert_array_equal(a, b)
    assert first.best_f < 0.2 * f(np.zeros(4))[0]
    assert np.all(a >= PROBLEM.lower) and np.all(a <= PROBLEM.upper)


def test_tell_checks_what_was_asked_and_accepts_a_leading_part():
    opt = optimizers.make("pso", particles=6)
    opt.setup(PROBLEM, 150)
    opt.start(np.zeros(4), 10.0, np.random.default_rng(0))
    X = opt.ask()
    with pytest.raises(UsageError, match="asked candidates"):
        opt.tell(X + 1, np.zeros(6))
    opt.tell(X[:2], np.array([3.0, 1.0]))  # the budget ran out after two
    assert opt.best_f == 1.0 and np.array_equal(opt.best_x, X[1])
    with pytest.raises(RuntimeError, match="without a pending ask"):
        opt.tell(X[:1], np.array([0.0]))


def test_nelder_mead_threads_stop_on_restart_and_close():
    before = threading.active_count()
    opt = optimizers.make("nelder-mead")
    opt.setup(PROBLEM, 100)
    for _ in range(3):
        opt.start(np.zeros(4), 1.0, np.random.default_rng(0))
        X = opt.ask()
        opt.tell(X, quadratic(np.ones(4) * 0.2)(X))
    opt.close()
    assert threading.active_count() == before


def test_fast_preset_refines_steps_and_extrapolates_motion():
    target = np.array([0.33, -0.47, 0.21, 0.04])  # off the 0.1 grid
    f = quadratic(target)
    paper = optimizers.make("hierarchical-greedy", preset="paper")
    fast = optimizers.make("hierarchical-greedy", preset="fast")
    run(paper, PROBLEM, f, np.zeros(4), 1000)
    run(fast, PROBLEM, f, np.zeros(4), 1000)
    assert fast.best_f < 0.1 * paper.best_f  # half, quarter, eighth steps get closer than the grid
    fast.setup(PROBLEM, 1000)
    fast.start(np.zeros(4), 1.0, np.random.default_rng(0))
    fast.start(np.full(4, 0.1), 1.0, np.random.default_rng(0))  # the next frame starts 0.1 further on
    np.testing.assert_allclose(fast.ask()[0], np.full(4, 0.2))  # so momentum tries 0.2 first


def test_tell_accepts_candidates_a_driver_rounded():
    opt = optimizers.make("pso", particles=4)
    opt.setup(PROBLEM, 150)
    opt.start(np.zeros(4), 10.0, np.random.default_rng(0))
    X = opt.ask()
    opt.tell(X.astype(np.float32), np.arange(4.0))  # float32 actions, as an env's action space gives
    assert opt.best_f == 0.0
