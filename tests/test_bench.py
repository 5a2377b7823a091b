import json

import pytest

from silenv.cli import main
from silenv.experiments.bench import (
    SEARCHES,
    BenchRecord,
    busy_processes,
    check_targets,
    format_markdown,
    format_report,
    run_benchmark,
)

TINY = dict(scenes=["hand"], resolutions=[(80, 60)], cameras=[3], batches=[1, 4], n_poses=4, min_seconds=0.01,
            agreement_poses=6, tracking_frames=3, env_seconds=0.05, search_frames=2, load=1)


@pytest.fixture(scope="module")
def records():
    return run_benchmark(backends=["raycast", "fast"], **TINY)


def test_one_run_measures_every_kind_for_every_backend(records):
    kinds = {(r.kind, r.backend) for r in records}
    for backend in ("raycast", "fast"):
        assert {("render", backend), ("agreement", backend), ("tracking", backend), ("env", backend)} <= kinds
    assert ("compile", "fast") in kinds and any(r.kind == "machine" for r in records)
    fast = [r for r in records if r.kind == "render" and r.backend == "fast"]
    assert {r.batch for r in fast} == {1, 4} and all(r.silhouettes_per_s > 0 for r in fast)
    agreement = next(r for r in records if r.kind == "agreement" and r.backend == "fast")
    assert agreement.poses == 6 and agreement.pixels_differing_from_raycast <= 2
    tracking = next(r for r in records if r.kind == "tracking" and r.backend == "fast")
    assert tracking.renders_per_frame == 150 and 0 < tracking.renders_used_per_frame <= 150
    json.dumps([r.to_dict() for r in records])  # serialisable


def test_every_search_is_measured_idle_and_beside_a_busy_process(records):
    searches = [r for r in records if r.kind == "search"]
    assert {(r.optimizer, r.scene, r.load) for r in searches} == {(label, scene, load) for label, scene, *_ in SEARCHES
                                                                  for load in (0, 1)}
    for r in searches:  # the budget clock holds: never more renders than the frame's budget
        assert 0 < r.renders_used_per_frame <= r.renders_per_frame and r.renders_per_s > 0 and r.tracking_fps > 0
    assert {r.load for r in records if r.kind == "count"} == {0, 1}
    targets = {t.what: t for t in check_targets(records)}
    loaded = targets["paper preset, 150 renders, hand, 2 cameras, 80x60, beside 1 busy process / idle"]
    idle = next(r for r in searches if r.optimizer.startswith("paper") and r.load == 0)
    busy = next(r for r in searches if r.optimizer.startswith("paper") and r.load == 1)
    assert loaded.reached == pytest.approx(busy.tracking_fps / idle.tracking_fps)


def test_busy_processes_run_during_the_block_and_are_gone_after():
    with busy_processes(2) as procs:
        assert all(p.poll() is None for p in procs)
    assert all(p.poll() is not None for p in procs)


def test_load_is_bounded():
    with pytest.raises(ValueError, match="--load .* must be at most"):
        run_benchmark(load=10_000)


def test_targets_say_what_was_reached_and_what_was_not_measured(records):
    targets = {t.what: t for t in check_targets(records)}
    hand = targets["fast, hand 80x60, 3 cameras, batched"]
    assert hand.reached == max(r.silhouettes_per_s for r in records
                               if r.kind == "render" and r.backend == "fast")
    assert targets["fast / raycast, hand 80x60, same run"].reached > 1
    assert targets["fast / mujoco, hand 80x60, same run"].passed is None  # mujoco was not in this run
    assert targets["fast, hand 160x120, 3 cameras, batched"].reached_text() == "not measured"
    report = format_report(records)
    assert "targets" in report and "n/a  fast, body / hand" in report
    markdown = format_markdown(records)
    assert markdown.startswith("Measured on: ") and "| `fast` |" in markdown


def test_target_figures_from_known_records():
    recs = [BenchRecord("render", "fast", "hand", 80, 60, 3, 64, silhouettes_per_s=150_000.0),
            BenchRecord("render", "mujoco", "hand", 80, 60, 3, 1, silhouettes_per_s=1_000.0),
            BenchRecord("render", "fast", "body", 80, 60, 3, 64, silhouettes_per_s=120_000.0)]
    targets = {t.what: t for t in check_targets(recs)}
    assert targets["fast / mujoco, hand 80x60, same run"].reached == 150
    assert targets["fast, body / hand, 80x60"].reached == pytest.approx(0.8)
    assert targets["fast, body / hand, 80x60"].passed is False


def test_bench_command_writes_json_and_markdown(tmp_path, capsys):
    out, md = tmp_path / "b" / "bench.json", tmp_path / "bench.md"
    assert main(["bench", "--backends", "fast", "--scenes", "hand", "--resolutions", "80x60", "--cameras", "1",
                 "--batches", "2", "--poses", "2", "--seconds", "0.01", "--agreement-poses", "0", "--tracking-frames",
                 "0", "--env-seconds", "0", "--search-frames", "0", "--quiet", "--json", str(out), "--markdown",
                 str(md)]) == 0
    rows = json.loads(out.read_text())
    assert {r["kind"] for r in rows} == {"machine", "compile", "render"}
    assert "| `fast` |" in md.read_text() and "wrote" in capsys.readouterr().out


def test_bench_refuses_a_folder_as_json_before_measuring(tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["bench", "--json", str(tmp_path), "--quiet"])
    assert exc.value.code == 2 and "is a folder; give a file name" in capsys.readouterr().err
