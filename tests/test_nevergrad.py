import json
import sys
import threading

import numpy as np
import pytest

pytest.importorskip("nevergrad")

from silenv.optimizers import OptionError, Problem  # noqa: E402
from silenv.optimizers.nevergrad_adapter import NevergradOptimizer  # noqa: E402
from test_optimizers import quadratic, run  # noqa: E402

import optimizers  # noqa: E402
from silenv.core.exceptions import UsageError  # noqa: E402
from silenv.tracking.build import build  # noqa: E402
from silenv.tracking.config import RunConfig

PROBLEM = Problem(-np.ones(5), np.ones(5), np.full(5, 0.05))
TARGET = np.array([0.3, -0.4, 0.25, -0.1, 0.45])


def wait_for_threads(before):
    """The threads still alive once every thread started since ``before`` (a set of threads) has ended or been
    waited for (nevergrad's recast threads end shortly after a stop: joined, not timed)."""
    for thread in set(threading.enumerate()) - before:
        thread.join(timeout=120)  # only a thread that never ends takes this long
    return {t for t in threading.enumerate() if t.is_alive()} - before


def test_made_by_name_and_described():
    opt = optimizers.make("nevergrad:TwoPointsDE", batch=4)
    assert isinstance(opt, NevergradOptimizer) and opt.name == "nevergrad:TwoPointsDE"
    assert opt.options == {"batch": 4, "sigma": 3.0} and repr(opt) == "NevergradTwoPointsDE(batch=4)"
    info = optimizers.describe("nevergrad:NGOpt")
    assert info["name"] == "nevergrad:NGOpt" and info["options"] == {"batch": 8, "sigma": 3.0}
    assert info["doc"].startswith("nevergrad's NGOpt.") and info["presets"] == {}
    assert "nevergrad:" not in " ".join(optimizers.available())
    every = optimizers.available(include_nevergrad=True)
    assert every[:len(optimizers.available())] == optimizers.available()
    assert {"nevergrad:NGOpt", "nevergrad:TwoPointsDE", "nevergrad:CMA", "nevergrad:PSO"} <= set(every)


def test_unknown_names_and_bad_options_say_what_to_do():
    with pytest.raises(OptionError, match=r"unknown nevergrad optimiser 'nevergrad:TwoPointDE'; close matches: "
                                          r"nevergrad:TwoPointsDE, .*available\(include_nevergrad=True\)"):
        optimizers.make("nevergrad:TwoPointDE")
    with pytest.raises(OptionError, match="close matches: nevergrad:NGOpt"):
        optimizers.describe("nevergrad:ngopt")
    with pytest.raises(OptionError, match="or any nevergrad optimiser as 'nevergrad:<Name>'"):
        optimizers.make("sgd")
    with pytest.raises(OptionError, match="option 'batch' must be a whole number of at least 1, got 0"):
        optimizers.make("nevergrad:CMA", batch=0)
    with pytest.raises(OptionError, match="option 'sigma' must be a positive, finite number"):
        optimizers.make("nevergrad:CMA", sigma=float("inf"))
    with pytest.raises(OptionError, match=r"unknown option\(s\) \['popsize'\]; options: \['batch', 'sigma'\]"):
        optimizers.make("nevergrad:CMA", popsize=8)
    with pytest.raises(OptionError, match="nevergrad:MicroSPSA asks one candidate at a time: set option 'batch' "
                                          "to 1, not 8"):
        optimizers.make("nevergrad:MicroSPSA")
    assert optimizers.make("nevergrad:MicroSPSA", batch=1).options["batch"] == 1


def test_without_nevergrad_the_name_says_how_to_install_it(monkeypatch):
    monkeypatch.setitem(sys.modules, "nevergrad", None)  # `import nevergrad` fails as if it were absent
    monkeypatch.delitem(sys.modules, "silenv.optimizers.nevergrad_adapter")
    with pytest.raises(OptionError, match=r"optimiser 'nevergrad:NGOpt' needs nevergrad: pip install "
                                          r"'silenv\[nevergrad\]'"):
        optimizers.make("nevergrad:NGOpt")
    with pytest.raises(OptionError, match="pip install"):
        optimizers.available(include_nevergrad=True)
    assert optimizers.available()[0] == "annealed-pf"  # silenv's own are not affected


@pytest.mark.parametrize("name", ["NGOpt", "TwoPointsDE"])
def test_reduces_the_error_of_a_quadratic(name):
    f = quadratic(TARGET)
    opt = optimizers.make(f"nevergrad:{name}")
    _, used = run(opt, PROBLEM, f, np.zeros(5), 300, seed=3)
    assert used == 300
    assert opt.best_f < 0.05 * f(np.zeros(5))[0]


@pytest.mark.parametrize("name", ["NGOpt", "TwoPointsDE", "CMA", "PSO"])
def test_deterministic_with_a_seed_and_inside_the_bounds(name):
    f = quadratic(np.array([2.0, -0.4, 0.25, -0.1, -3.0]))  # two DOFs want to leave the box
    x0 = np.array([1.0, 0.0, 0.0, 0.0, -1.0])  # starting on the bounds
    a, _ = run(optimizers.make(f"nevergrad:{name}"), PROBLEM, f, x0, 100, seed=5)
    b, _ = run(optimizers.make(f"nevergrad:{name}"), PROBLEM, f, x0, 100, seed=5)
    c, _ = run(optimizers.make(f"nevergrad:{name}"), PROBLEM, f, x0, 100, seed=6)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    assert np.all(a >= PROBLEM.lower) and np.all(a <= PROBLEM.upper)


def test_sigma_is_in_steps_of_each_dof_around_the_start_pose():
    problem = Problem(-np.ones(2), np.ones(2), np.array([0.002, 0.02]))
    opt = optimizers.make("nevergrad:RandomSearch", batch=400, sigma=2.0)
    opt.setup(problem, 400)
    x0 = np.array([0.1, -0.2])
    opt.start(x0, 1.0, np.random.default_rng(0))
    X = opt.ask()
    np.testing.assert_allclose(X.mean(axis=0), x0, atol=0.005)
    np.testing.assert_allclose(X.std(axis=0), 2.0 * problem.steps, rtol=0.15)


def test_asks_batches_until_its_budget_is_spent_and_starts_afresh_each_frame():
    opt = optimizers.make("nevergrad:TwoPointsDE")
    opt.setup(PROBLEM, 20)
    f = quadratic(TARGET)
    for frame in range(2):
        opt.start(np.zeros(5), float(f(np.zeros(5))[0]), np.random.default_rng(frame))
        sizes = []
        while (X := opt.ask()) is not None:
            sizes.append(len(X))
            opt.tell(X, f(X))
        assert sizes == [8, 8, 4]


def test_a_partial_tell_keeps_the_best_of_what_was_evaluated():
    opt = optimizers.make("nevergrad:CMA")
    opt.setup(PROBLEM, 150)
    opt.start(np.zeros(5), 10.0, np.random.default_rng(0))
    X = opt.ask()
    opt.tell(X[:3], np.array([4.0, 2.0, 3.0]))  # the frame's renders ran out after three
    assert opt.best_f == 2.0 and np.array_equal(opt.best_x, X[1])
    with pytest.raises(UsageError, match="without a pending ask"):
        opt.tell(X[3:], np.zeros(5))
    opt.start(np.zeros(5), 10.0, np.random.default_rng(1))  # the next frame
    assert opt.best_f == 10.0 and opt.ask().shape == (8, 5)


def test_without_a_budget_it_asks_on_unless_the_algorithm_needs_one():
    with pytest.raises(OptionError, match="nevergrad:NGOpt needs a render budget per frame"):
        optimizers.make("nevergrad:NGOpt").setup(PROBLEM, None)
    opt = optimizers.make("nevergrad:TwoPointsDE", batch=4)
    opt.setup(PROBLEM, None)
    opt.start(np.zeros(5), 1.0, np.random.default_rng(0))
    for _ in range(10):
        X = opt.ask()
        opt.tell(X, quadratic(TARGET)(X))
    assert X.shape == (4, 5)


def test_no_nevergrad_thread_outlives_its_optimizer():
    before = set(threading.enumerate())
    f = quadratic(TARGET)
    opt = optimizers.make("nevergrad:BFGS", batch=1)  # runs scipy in a thread of its own
    for seed in range(3):
        run(opt, PROBLEM, f, np.zeros(5), 30, seed=seed)  # `run` closes it after each frame
    # NGOpt's surrogate fit runs Powell in a thread; when that fit fails (numpy >= 2.4) the thread must end too
    run(optimizers.make("nevergrad:NGOpt"), PROBLEM, f, np.zeros(5), 60)
    assert wait_for_threads(before) == set()


def test_tracks_a_sequence_end_to_end():
    config = RunConfig(optimizer="nevergrad:TwoPointsDE", frames=3, renders_per_frame=150, resolution="80x60")
    result = build(config).track()
    assert len(result.records) == 3 and np.all(result.renders <= 150) and np.all(result.renders > 0)
    assert result.settings["optimizer"] == "nevergrad:TwoPointsDE"
    np.testing.assert_array_equal(build(config).track().poses, result.poses)  # the same seed, the same run


def test_the_command_line_takes_nevergrad_names(tmp_path, capsys):
    from silenv.cli import main

    out = tmp_path / "run"
    assert main(["track", "--optimizer", "nevergrad:TwoPointsDE", "--frames", "2", "--budget", "40", "--no-video",
                 "--quiet", "--out", str(out)]) == 0
    assert json.loads((out / "summary.json").read_text())["optimizer"] == "nevergrad:TwoPointsDE"
