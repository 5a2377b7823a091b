import os

import numpy as np
import pytest
import silenv.optimizers as optimizers
from silenv.optimizers import OptionError

import silenv
from silenv.cli import main
from silenv.input.sequences import make_sequence
from silenv.tracking.objective import Objective

RES = (80, 60)
REFERENCE = os.path.join(os.path.dirname(__file__), "data", "greedy_paper_reference.npz")


@pytest.fixture(scope="module")
def hand2():
    return silenv.make_renderer(silenv.load_scene("hand", cameras=2), "raycast", RES)


@pytest.mark.parametrize("name", optimizers.available())
def test_every_registered_optimizer_lowers_the_error_on_a_static_frame(hand2, name):
    space = hand2.scene.pose_space
    seq = make_sequence("static", hand2, frames=1)
    start = space.offset({"root_tx": 0.006, "root_rz": 6, "index_flex1": 12, "little_abd": -8})
    obj = Objective(hand2, "xor", None)
    obj.set_target(seq.target(0))
    start_error = obj.evaluate(start)
    options = {"particles": 10} if name == "pso" else {}
    result = silenv.Tracker(hand2, name, renders_per_frame=150, **options).run(seq, start=start)
    assert result.records[0].error < 0.8 * start_error
    assert result.records[0].renders <= 150


def test_greedy_recovers_a_static_pose_from_a_perturbation(hand2):
    space = hand2.scene.pose_space
    seq = make_sequence("static", hand2, frames=3)
    start = space.offset({"root_tx": 0.004, "root_rz": 4, "index_flex1": 8, "middle_abd": -4, "little_abd": 6})
    result = silenv.Tracker(hand2, "hierarchical-greedy").run(seq, start=start)
    last = result.records[-1]
    assert last.error == 0 and last.iou == 1.0
    np.testing.assert_allclose(space.difference(last.pose, last.truth), 0.0, atol=1e-9)


def test_tracking_accuracy_on_a_slow_hand_sequence(hand2):
    """Measured here (raycast, 80x60, 2 cameras, flexion at half speed, 30 frames): 1.47 deg, 0.94 mm."""
    seq = make_sequence("flexion", hand2, frames=30, speed=0.5)
    summary = silenv.Tracker(hand2, "hierarchical-greedy", renders_per_frame=150).run(seq).summary()
    assert summary["mean_dof_error_deg"] < 2.0
    assert summary["mean_joint_error_mm"] < 1.5
    assert summary["mean_iou"] > 0.98
    assert summary["frames"] == 30 and summary["tracking_loss_rate"] == 0.0


def test_tracking_is_deterministic_with_a_seed(hand2):
    seq = make_sequence("random", hand2, frames=4, seed=2)
    runs = [silenv.Tracker(hand2, "pso", renders_per_frame=48, seed=s, particles=8).run(seq).poses for s in (1, 1, 2)]
    np.testing.assert_array_equal(runs[0], runs[1])
    assert not np.array_equal(runs[0], runs[2])


def test_a_budget_too_small_for_the_greedy_search_is_refused(hand2):
    with pytest.raises(OptionError, match="needs a budget of at least 42 renders per frame for this problem of 21"):
        silenv.Tracker(hand2, "hierarchical-greedy", renders_per_frame=30)


class SimulatedClock:
    """A wall clock for tests: each reading moves it on by ``tick`` seconds, and sleeping by the time slept."""

    def __init__(self, tick: float):
        self.now, self.tick, self.slept = 0.0, tick, 0.0

    def __call__(self) -> float:
        self.now += self.tick
        return self.now

    def sleep(self, seconds: float) -> None:
        self.now += seconds
        self.slept += seconds


def test_realtime_mode_records_every_frame_and_skips_what_it_is_late_for(hand2):
    seq = make_sequence("flexion", hand2, frames=10)
    clock = SimulatedClock(tick=0.004)  # a slow machine: every look at the clock costs 4 ms of a 10 ms frame
    result = silenv.Tracker(hand2, "random-search", realtime_hz=100.0, clock=clock, sleep=clock.sleep).run(seq)
    assert [r.frame for r in result.records] == list(range(10))
    skipped = [r for r in result.records if r.skipped]
    assert skipped and all(r.renders == 0 for r in skipped) and not result.records[0].skipped
    assert result.summary()["realtime_hz"] == 100.0


def test_realtime_mode_waits_for_frames_it_is_early_for(hand2):
    seq = make_sequence("static", hand2, frames=5)
    clock = SimulatedClock(tick=1e-5)  # a fast machine: the search converges long before each frame's end
    result = silenv.Tracker(hand2, "hierarchical-greedy", realtime_hz=50.0, clock=clock, sleep=clock.sleep).run(seq)
    assert [r.frame for r in result.records] == list(range(5)) and not any(r.skipped for r in result.records)
    assert clock.slept > 4 * 0.02 * 0.9  # it slept through most of four 20 ms slots, waiting for the frames


def test_track_command_writes_the_report(tmp_path, capsys):
    out = tmp_path / "demo"
    assert main(["track", "--scene", "hand", "--sequence", "flexion", "--cameras", "2", "--frames", "5",
                 "--budget", "60", "--quiet", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "mean_dof_error_deg" in text and "frames_per_second" in text
    assert {p.name for p in out.iterdir()} == {"metrics.csv", "summary.json", "error.png", "angles.png", "video.mp4",
                                               "report.html"}
    assert f"open {out / 'report.html'} in a browser" in text


@pytest.mark.parametrize("args, message", [
    (["--optimizer", "adam"], "invalid choice: 'adam' (choose from 'annealed-pf', 'cma-es', 'coordinate-descent'"),
    (["--sequence", "wave"], "unknown sequence 'wave'"),
    (["--budget", "10"], "needs a budget of at least 42"),
])
def test_track_command_explains_bad_input(tmp_path, capsys, args, message):
    with pytest.raises(SystemExit) as exc:
        main(["track", "--frames", "2", "--quiet", "--out", str(tmp_path / "x"), *args])
    assert exc.value.code == 2
    assert message in capsys.readouterr().err


@pytest.mark.parametrize("backend", ["raycast", "fast"])
@pytest.mark.parametrize("scene_name, sequence, frames", [("hand", "flexion", 16), ("body", "arms-cross", 8)])
def test_the_paper_preset_finds_the_poses_it_found_before_the_fast_engine(scene_name, sequence, frames, backend):
    """``data/greedy_paper_reference.npz`` holds what commit aaefe96 (one probe per evaluation, images kept
    per pose) tracked with the raycast backend: 2 cameras, 80x60, 150 renders, ``speed=2``, low noise with
    seed 3, ``init_noise=1``. Asking for both probes at once and counting pixels in the kernel must change
    nothing: the same poses, renders per frame and errors (many frames end on the budget)."""
    ref = np.load(REFERENCE)
    renderer = silenv.make_renderer(silenv.load_scene(scene_name, cameras=2), backend, RES)
    seq = make_sequence(sequence, renderer, frames=frames, speed=2.0, noise="low", seed=3)
    result = silenv.Tracker(renderer, "hierarchical-greedy", renders_per_frame=150, seed=0).run(seq, init_noise=1.0)
    np.testing.assert_array_equal(result.poses, ref[f"{scene_name}_poses"])
    np.testing.assert_array_equal(result.renders, ref[f"{scene_name}_renders"])
    np.testing.assert_array_equal(result.errors, ref[f"{scene_name}_errors"])
    assert 150 in result.renders  # the budget-cut path is exercised


def test_listeners_hear_every_frame_as_it_closes():
    """A live view or a log (Run.track(listeners=...), BaseTracker.run): each frame's record, in order, the same
    records the result holds."""
    from silenv.tracking.build import build

    heard = []
    run = build(frames=5, renders_per_frame=60)
    result = run.track(listeners=[heard.append, lambda record: heard.append(record.frame)])
    assert heard[::2] == result.records and heard[1::2] == [0, 1, 2, 3, 4]
