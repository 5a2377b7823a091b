"""silenv compare: grid expansion, one table, resuming after a kill, the local pool and Ray agreeing, plots."""

import csv
import json
import os
import re
import shutil
from importlib import resources
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest

from silenv.cli import main
from silenv.core.exceptions import InputError, OptionError, OutputError
from silenv.experiments.sweep import load_sweep, read_results, results_table, run_folder, run_sweep, sweep_from_dict
from silenv.experiments.sweep_report import plot_sweep
from silenv.tracking.config import RunConfig

TINY: dict[str, Any] = {
    "name": "tiny",
    "base": {"frames": 3, "resolution": "40x30", "cameras": 1},
    "grid": {"optimizer": ["hierarchical-greedy", "random-search"],
             "motion": [{"label": "hand flexion", "scene": "hand", "sequence": "flexion"},
                        {"scene": "body", "sequence": "arm-raise"}]},
    "seeds": 2,
}
# what differs between two executions of one run: the clock
_TIMING = {"frames_per_second", "wall_seconds", "seconds"}


def _table(path: Path) -> list[dict[str, str]]:
    with path.open() as fh:
        return list(csv.DictReader(fh))


def _without_timing(rows: list[dict[str, str]]) -> list[dict[str, str]]:
    return [{k: v for k, v in r.items() if k not in _TIMING} for r in rows]


def test_a_grid_expands_to_every_combination_with_labels_and_settings():
    sweep = sweep_from_dict(TINY)
    assert sweep.axes == ["optimizer", "motion", "seed"]
    assert len(sweep.runs) == 2 * 2 * 2
    first = sweep.runs[0]
    assert first.labels == {"optimizer": "hierarchical-greedy", "motion": "hand flexion", "seed": "0"}
    config = first.config
    assert (config.scene, config.sequence, config.frames, config.seed) == ("hand", "flexion", 3, 0)
    assert sweep.runs[2].labels["motion"] == "scene=body, sequence=arm-raise"
    assert len({r.run_id for r in sweep.runs}) == 8  # each run its own identity


def test_labels_the_grid_gives_a_method_or_a_motion_are_kept_to_name_them_and_written_in_the_table():
    sweep = sweep_from_dict({**TINY, "grid": {
        "method": [{"label": "greedy, paper", "optimizer": "hierarchical-greedy", "preset": "paper"},
                   {"optimizer": "random-search"}],
        "motion": TINY["grid"]["motion"], "renders_per_frame": [40]}})
    named = [(r.labels["method"], r.labels["motion"], r.named) for r in sweep.runs[::2]]
    assert named == [
        ("greedy, paper", "hand flexion", {"method": "greedy, paper", "motion": "hand flexion"}),
        ("greedy, paper", "scene=body, sequence=arm-raise", {"method": "greedy, paper"}),  # no label: no name
        ("optimizer=random-search", "hand flexion", {"motion": "hand flexion"}),
        ("optimizer=random-search", "scene=body, sequence=arm-raise", {}),
    ]
    # a labelled group that sets neither names neither; two labelled axes that set a method name it together
    other = sweep_from_dict({**TINY, "grid": {"size": [{"label": "small", "resolution": "40x30"}],
                                              "search": [{"label": "greedy", "optimizer": "hierarchical-greedy"}],
                                              "tuning": [{"label": "paper", "preset": "paper"}]}})
    assert other.runs[0].named == {"method": "greedy + paper"}
    table = results_table(sweep, [{"run_id": r.run_id, "status": "done"} for r in sweep.runs[:3]])
    assert [(row["label.method"], row["label.motion"]) for row in table] == [
        ("greedy, paper", "hand flexion"), ("greedy, paper", "hand flexion"), ("greedy, paper", "")]


@pytest.mark.parametrize("labels, message", [
    (["greedy", "greedy"], "gives the label 'greedy' to two groups"),
    (["", "b"], "a non-empty text; got ''"),
    ([None, "b"], "a non-empty text; got None"),
    ([["a"], "b"], "a non-empty text; got ['a']"),
])
def test_a_label_must_be_a_name_of_its_own(labels, message):
    method = [{"label": labels[0], "optimizer": "hierarchical-greedy"}, {"label": labels[1], "optimizer": "cma-es"}]
    with pytest.raises(InputError, match=re.escape(message)):
        sweep_from_dict({**TINY, "grid": {"method": method}})


@pytest.mark.parametrize("change, message", [
    ({"grid": {"optimizer": []}}, "non-empty list"),
    ({"grid": {"motion": ["flexion"]}}, "axis 'motion' is not a run setting"),
    ({"grid": {"optimizer": ["no-such"]}}, "unknown optimiser 'no-such'"),
    ({"grid": {"renders_per_frame": [0]}}, "the run (renders_per_frame 0; seed 0) is not valid"),
    ({"seeds": 0}, "'seeds' must be a count of at least 1"),
    ({"grid": {"seed": [1, 2]}}, "give seeds with 'seeds'"),
    ({"base": {"frames": 2}, "grid": {"frames": [2, 2]}}, "give the same run"),
    ({"runs": 3}, "unknown key(s) ['runs']"),
    ({"grid": {"sequence": ["leap:$NO_SUCH_VARIABLE/x.json"]}}, "$NO_SUCH_VARIABLE is not set"),
    ({"grid": {"sequence": ["masks:/no/such/folder"]}}, "the masks folder /no/such/folder does not exist"),
])
def test_bad_sweep_files_are_refused_before_any_run_saying_what_is_wrong(change, message):
    data = {"grid": {"optimizer": ["random-search"]}, **change}
    with pytest.raises((InputError, OptionError)) as exc:
        sweep_from_dict(data)
    assert message in str(exc.value)


def test_a_sweep_file_reads_yaml_expands_variables_and_anchors_paths(tmp_path, monkeypatch):
    (tmp_path / "motion.bvh").write_text("not read until the run")
    monkeypatch.setenv("MY_BUDGET_SEQ", "flexion")
    (tmp_path / "s.yaml").write_text("grid:\n  sequence: [$MY_BUDGET_SEQ, 'bvh:motion.bvh']\n")
    sweep = load_sweep(tmp_path / "s.yaml")
    assert [r.config.sequence for r in sweep.runs] == ["flexion", f"bvh:{(tmp_path / 'motion.bvh').resolve()}"]
    assert sweep.runs[1].labels["sequence"] == "bvh:motion"
    (tmp_path / "bad.yaml").write_text("grid: [unclosed")
    with pytest.raises(InputError, match="not valid YAML"):
        load_sweep(tmp_path / "bad.yaml")


def test_a_sweep_writes_one_row_per_run_and_records_runs_that_cannot_work(tmp_path):
    data = {**TINY, "grid": {**TINY["grid"], "renders_per_frame": [20, 60]}}
    table = run_sweep(sweep_from_dict(data), tmp_path, workers=1, progress=False)
    rows = _table(table)
    assert len(rows) == 16 and len({r["run_id"] for r in rows}) == 16
    failed = [r for r in rows if r["status"] == "failed"]
    # the greedy search needs 2 renders per DOF: a budget of 20 is refused for the hand (21 DOF) and body (28)
    assert {(r["axis.optimizer"], r["axis.renders_per_frame"]) for r in failed} == {("hierarchical-greedy", "20")}
    assert all("renders_per_frame" in r["message"] for r in failed)
    done = [r for r in rows if r["status"] == "done"]
    assert all(0 < float(r["mean_iou"]) <= 1 and float(r["mean_renders_used"]) <= float(r["config.renders_per_frame"])
               for r in done)
    assert all((tmp_path / "runs" / r["run_dir"] / "metrics.csv").exists() for r in done)
    again = run_sweep(sweep_from_dict(data), tmp_path, workers=1, progress=False)  # nothing left to do
    assert _table(again) == rows


def test_a_cut_last_line_is_dropped_and_cut_from_the_record(tmp_path):
    (tmp_path / "results.jsonl").write_text('{"run_id": "a", "status": "done"}\n{"run_id": "b", "sta')
    assert [r["run_id"] for r in read_results(tmp_path)] == ["a"]
    assert (tmp_path / "results.jsonl").read_text() == '{"run_id": "a", "status": "done"}\n'
    (tmp_path / "results.jsonl").write_text('{"run_id": "a"}\nbroken\n{"run_id": "c"}\n')
    with pytest.raises(InputError, match="line 2, is damaged"):
        read_results(tmp_path)


def test_the_local_pool_gives_the_table_of_a_single_process(tmp_path):
    sweep = sweep_from_dict(TINY)
    serial = _table(run_sweep(sweep, tmp_path / "serial", workers=1, progress=False))
    pooled = _table(run_sweep(sweep, tmp_path / "pool", workers=2, progress=False))
    assert _without_timing(pooled) == _without_timing(serial)


def test_ray_gives_the_same_table_as_the_local_pool(tmp_path):
    ray = pytest.importorskip("ray")
    sweep = sweep_from_dict({**TINY, "seeds": 1})
    local = _table(run_sweep(sweep, tmp_path / "local", workers=1, progress=False))
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False,
             runtime_env={"env_vars": {"MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}})
    try:
        on_ray = _table(run_sweep(sweep, tmp_path / "ray", ray="auto", progress=False))
    finally:
        ray.shutdown()
    assert _without_timing(on_ray) == _without_timing(local)


def test_plots_and_report_come_from_the_table(tmp_path, capsys):
    data = {**TINY, "grid": {**TINY["grid"], "renders_per_frame": [40, 80]}, "seeds": 1}
    data["grid"]["optimizer"] = ["random-search", "cma-es"]
    table = run_sweep(sweep_from_dict(data), tmp_path, workers=1, progress=False)
    assert main(["plot", str(table), "--out", str(tmp_path / "plots")]) == 0
    plots = tmp_path / "plots"
    assert (plots / "accuracy_vs_renders_per_frame.png").stat().st_size > 10_000
    assert {p.name for p in plots.glob("angles_*.png")} == {"angles_0.png", "angles_1.png"}
    report = (plots / "report.md").read_text()
    # the method and the budget in columns of their own; a motion by its label in the sweep file, else its settings
    assert "| hand flexion | random-search | 40 | " in report and "| body / arm-raise | random-search | 40 | " in report
    assert "![accuracy_vs_renders_per_frame](accuracy_vs_renders_per_frame.png)" in report
    assert "data:image/png;base64," in (plots / "report.html").read_text()
    with pytest.raises(SystemExit):
        main(["plot", str(tmp_path / "runs")])  # a folder without a table
    assert "no sweep table at" in capsys.readouterr().err


def test_an_interrupted_run_is_not_recorded_and_stops_the_sweep(tmp_path, monkeypatch):
    import silenv.tracking.build

    track = silenv.tracking.build.Run.track

    def cut_short(self, progress=False):
        result = track(self, progress)
        result.interrupted = True  # as Ctrl-C in the middle of the run leaves it
        return result

    monkeypatch.setattr(silenv.tracking.build.Run, "track", cut_short)
    with pytest.raises(KeyboardInterrupt):
        run_sweep(sweep_from_dict(TINY), tmp_path, workers=1, progress=False)
    assert read_results(tmp_path) == []  # the cut run is not taken for a finished one


def test_a_run_that_raises_is_recorded_failed_and_can_be_retried(tmp_path, monkeypatch):
    import silenv.experiments.sweep

    build = silenv.experiments.sweep.build
    broken = {"on": True}

    def flaky(config, *args, **kwargs):
        if broken["on"] and config.optimizer == "random-search":
            raise RuntimeError("a library's bug")
        return build(config, *args, **kwargs)

    monkeypatch.setattr(silenv.experiments.sweep, "build", flaky)
    sweep = sweep_from_dict({**TINY, "seeds": 1})
    rows = _table(run_sweep(sweep, tmp_path, workers=1, progress=False))
    failed = [r for r in rows if r["status"] == "failed"]
    assert len(rows) == 4 and len(failed) == 2 and failed[0]["message"] == "RuntimeError: a library's bug"
    broken["on"] = False
    assert _table(run_sweep(sweep, tmp_path, workers=1, progress=False)) == rows  # not retried unless asked
    retried = _table(run_sweep(sweep, tmp_path, workers=1, progress=False, retry_failed=True))
    assert [r["status"] for r in retried] == ["done"] * 4


def test_one_sweep_at_a_time_into_a_folder_and_never_into_a_file_or_a_tracking_run(tmp_path):
    import fcntl

    sweep = sweep_from_dict({**TINY, "seeds": 1})
    (tmp_path / "busy").mkdir()
    with (tmp_path / "busy" / ".sweep.lock").open("w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        with pytest.raises(OutputError, match="another sweep is running into"):
            run_sweep(sweep, tmp_path / "busy", workers=1, progress=False)
    (tmp_path / "file").write_text("x")
    with pytest.raises(OutputError, match="is a file"):
        run_sweep(sweep, tmp_path / "file", workers=1, progress=False)
    (tmp_path / "track").mkdir()
    (tmp_path / "track" / "summary.json").write_text("{}")
    with pytest.raises(OutputError, match="holds a tracking run"):
        run_sweep(sweep, tmp_path / "track", workers=1, progress=False)


@pytest.mark.parametrize("text, message", [
    ("grid:\n  optimizer: [cma-es, pso]\n  optimizer: [random-search]\n", "key(s) ['optimizer'] given twice"),
    ("grid:\n  optimizer: [no-such-optimizer]\n", "unknown optimiser 'no-such-optimizer'"),
    ("grid:\n  sequence: ['leap:missing.json']\n", "missing.json is not a file"),
    ("grid:\n  optimizer: ['sb3:nowhere']\n", "holds no trained policy"),
    ("grid:\n  sequence: [flexon]\n", "unknown sequence 'flexon' for scene 'hand'; available: abduction, flexion"),
    ("grid:\n  seed_like: [{fps: 10}]\n  renders_per_frame: " + str(list(range(60, 161))) + "\nseeds: 100\n",
     "more than 10,000"),
])
def test_mistakes_only_a_run_would_meet_are_refused_before_any_run(tmp_path, text, message):
    (tmp_path / "s.yaml").write_text(text)
    with pytest.raises((InputError, OptionError)) as exc:
        load_sweep(tmp_path / "s.yaml")
    assert message in str(exc.value)


def test_bad_workers_and_ray_addresses_are_refused_at_once(tmp_path, capsys):
    config = tmp_path / "s.json"
    config.write_text(json.dumps({**TINY, "seeds": 1}))
    for args, message in ((["--workers", "0"], "--workers (workers) must be a whole number of at least 1"),
                          (["--workers", "100000"], "100,000 worker processes, more than 256"),
                          (["--ray", "127.0.0.1:1"], "nothing answers there")):
        with pytest.raises(SystemExit):
            main(["compare", str(config), "--out", str(tmp_path / "o"), "--quiet", *args])
        assert message in capsys.readouterr().err


def test_a_sweep_of_one_seed_reports_means_without_a_spread(tmp_path):
    sweep = tmp_path / "one.yaml"
    sweep.write_text("name: one seed\nbase: {frames: 2, resolution: 40x30}\ngrid: {renders_per_frame: [50, 60]}\n"
                     "seeds: 1\n")
    assert main(["compare", str(sweep), "--out", str(tmp_path / "out"), "--workers", "1", "--quiet"]) == 0
    report = (tmp_path / "out" / "report.md").read_text()
    rows = [line for line in report.splitlines() if line.startswith("| hand")]
    assert len(rows) == 2 and all(" ± n/a" in row and "nan" not in row for row in rows)


def test_real_input_paths_in_a_sweep_file_are_taken_from_its_folder(tmp_path):
    (tmp_path / "masks").mkdir()
    cv2.imwrite(str(tmp_path / "masks" / "0.png"), np.full((12, 16), 255, np.uint8))
    sweep = sweep_from_dict({"grid": {"sequence": ["masks:masks"]}}, folder=tmp_path)
    assert {run.config.sequence for run in sweep.runs} == {f"masks:{(tmp_path / 'masks').resolve()}"}


def test_a_folder_of_another_sweep_is_refused_but_adding_seeds_is_not(tmp_path):
    run_sweep(sweep_from_dict({**TINY, "seeds": 1}), tmp_path, workers=1, progress=False)
    run_sweep(sweep_from_dict({**TINY, "seeds": 2}), tmp_path, workers=1, progress=False)  # more of the same
    other = sweep_from_dict({**TINY, "base": {**TINY["base"], "frames": 2}})
    with pytest.raises(OutputError, match=r"holds another sweep \(8 of its runs are not in this sweep file\)"):
        run_sweep(other, tmp_path, workers=1, progress=False)
    assert len(read_results(tmp_path)) == 8  # nothing replaced


@pytest.mark.parametrize("write, message", [
    (lambda p: p.write_bytes(bytes(range(256)) * 4), r"is not text \(UTF-8\)"),
    (lambda p: p.write_text("name: x\n" + "# padding\n" * 200_000), "bytes, more than 1,048,576"),
    (lambda p: p.write_text("a: &a [x, x, x, x, x, x, x, x, x, x]\n"
                            + "".join(f"a{i}: &a{i} [{', '.join(['*a' if i == 0 else f'*a{i - 1}'] * 10)}]\n"
                                      for i in range(6))
                            + "name: bomb\ngrid: {optimizer: [pso]}\n"), "expands to more than 100,000 values"),
    (lambda p: p.write_text(json.dumps({"name": "big", "grid": {f"a{i}": [{"seed": 0}] * 256 for i in range(8)}})),
     "the grid makes 18,446,744,073,709,551,616 runs, more than 10,000"),
])
def test_sweep_files_that_would_hang_or_exhaust_memory_are_refused_at_once(tmp_path, write, message):
    path = tmp_path / "sweep.yaml"
    write(path)
    with pytest.raises(InputError, match=message):
        load_sweep(path)


def test_compare_exits_non_zero_when_runs_fail(tmp_path, capsys):
    some = tmp_path / "some.json"
    some.write_text(json.dumps({"name": "some", "base": {"frames": 2, "resolution": "40x30", "cameras": 1,
                                                          "renders_per_frame": 12},
                                "grid": {"optimizer": ["random-search", "hierarchical-greedy"]}}))
    assert main(["compare", str(some), "--out", str(tmp_path / "a"), "--quiet", "--workers", "1"]) == 1
    assert "1 of 2 runs failed" in capsys.readouterr().err  # the greedy search needs 42 renders for 21 DOFs
    every = tmp_path / "every.json"
    every.write_text(json.dumps({"name": "every", "base": {"frames": 2, "resolution": "40x30", "cameras": 1,
                                                            "renders_per_frame": 12},
                                 "grid": {"optimizer": ["hierarchical-greedy", "coordinate-descent"]}}))
    assert main(["compare", str(every), "--out", str(tmp_path / "b"), "--quiet", "--workers", "1"]) == 2
    assert "2 of 2 runs failed" in capsys.readouterr().err


def test_plot_refuses_an_edited_table_and_an_unwritable_folder_saying_why(tmp_path, capsys):
    table = run_sweep(sweep_from_dict({**TINY, "seeds": 1}), tmp_path / "s", workers=1, progress=False)
    rows = _table(table)
    rows[1]["mean_iou"] = "high"
    with (tmp_path / "edited.csv").open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    with pytest.raises(SystemExit) as exc:
        main(["plot", str(tmp_path / "edited.csv")])
    assert exc.value.code == 2
    assert "column 'mean_iou' holds text where a number belongs (row 3: 'high')" in capsys.readouterr().err
    in_the_way = tmp_path / "a_file"  # a folder under a file cannot be made, even by root
    in_the_way.write_text("x")
    with pytest.raises(SystemExit) as exc:
        main(["plot", str(table), "--out", str(in_the_way / "plots")])
    assert exc.value.code == 2 and "cannot write the plots and report into" in capsys.readouterr().err


# --- run folders, links and older sweep folders --------------------------------------------------------
_FOLDER = re.compile(r"[a-z0-9._-]{1,80}")


@pytest.fixture(scope="module")
def two_seeds(tmp_path_factory) -> Path:
    """TINY run once (two seeds per method and motion), for the tests below to read or copy, never to change."""
    out = tmp_path_factory.mktemp("two_seeds")
    run_sweep(sweep_from_dict(TINY), out, workers=1, progress=False)
    return out


def _hrefs(page: str) -> list[str]:
    """The links to the runs' own pages (the overlays' links are under overlays/)."""
    return re.findall(r'<a href="([^"]+/report\.html)">seed \d+</a>', page)


def test_run_folders_are_named_by_method_budget_scene_sequence_seed_and_a_short_hash(two_seeds):
    rows = _table(two_seeds / "results.csv")
    names = [r["run_dir"] for r in rows]
    assert all(_FOLDER.fullmatch(n) for n in names) and len(set(names)) == len(rows) == 8
    for r in rows:
        assert r["run_dir"] == (f"{r['axis.optimizer']}-150-{r['config.scene']}-{r['config.sequence']}-"
                                f"seed{r['config.seed']}-{r['run_id'][:8]}")
    assert sorted(os.listdir(two_seeds / "runs")) == sorted(names)  # no folder left under the run's hash
    assert all((two_seeds / "runs" / n / "summary.json").exists() for n in names)
    recorded = json.loads((two_seeds / "sweep.json").read_text())["runs"]
    assert [r["run_dir"] for r in recorded] == names


def test_a_run_folder_name_is_a_bounded_slug_of_its_settings():
    hand = str(Path(__file__).parents[1] / "scenes" / "hand.xml")
    config = RunConfig(scene=hand, optimizer="pso", preset="forth", renders_per_frame=1600,
                       sequence="bvh:/nowhere/CMU 13_26 Walk, Fast!.bvh", seed=3)
    assert run_folder(config, "0123456789abcdef") == "pso-forth-1600-hand-bvh-cmu-13_26-walk-fast-seed3-01234567"
    described = RunConfig(scene=hand.replace(".xml", ".json"), sequence="flexion")  # a description: its name too
    assert run_folder(described, "0123456789abcdef") == "hierarchical-greedy-150-hand-flexion-seed0-01234567"
    long = RunConfig(optimizer="nevergrad:" + "TwoPoints" * 20, sequence="bvh:/x/" + "Walk" * 50 + ".bvh", seed=12)
    name = run_folder(long, "fedcba9876543210")
    assert _FOLDER.fullmatch(name) and name.startswith("nevergrad-twopointstwopo-150-hand-bvh-walkwalk")
    assert name.endswith("-seed12-fedcba98")
    longest = RunConfig(optimizer="nevergrad:" + "TwoPoints" * 20, preset="Wide" * 10, scene=hand, seed=123456,
                        sequence="bvh:/x/" + "Walk" * 50 + ".bvh", renders_per_frame=10_000)
    # 80 characters: the sequence is cut off to keep the seed and the hash whole
    assert run_folder(longest, "fedcba9876543210") == \
        "nevergrad-twopointstwopo-widewidewidewidewidewide-10000-hand-seed123456-fedcba98"


def test_runs_whose_names_and_short_hashes_clash_take_their_whole_run_id(monkeypatch):
    import silenv.experiments.sweep

    monkeypatch.setattr(silenv.experiments.sweep, "_SHORT_HASH", 0)  # every name the same but for its frames
    sweep = sweep_from_dict({"grid": {"frames": [2, 3]}})
    assert [r.run_dir for r in sweep.runs] == [f"hierarchical-greedy-150-hand-flexion-seed0-{r.run_id}"
                                               for r in sweep.runs]


def test_the_report_links_each_seed_of_each_row_to_its_run_page(two_seeds, tmp_path):
    written = plot_sweep(two_seeds / "results.csv", tmp_path / "plots")
    assert written.notes == []
    page = written["html"].read_text()
    rows = page.split("</table>")[0].split("<tr>")[2:]  # the sweep table's rows, after its header
    assert len(rows) == 4
    for row in rows:
        hrefs = _hrefs(row)
        assert [Path(h).parent.name.split("-seed")[1][0] for h in hrefs] == ["0", "1"]
        assert all((tmp_path / "plots" / h).resolve().is_file() and not Path(h).is_absolute() for h in hrefs)
        method = re.search(r"<td>[^<]+</td><td>([^<]+)</td>", row)
        assert method and all(Path(h).parent.name.startswith(f"{method.group(1)}-150-") for h in hrefs)


def test_resuming_runs_only_what_is_missing_and_replaces_a_run_folder_left_by_a_kill(two_seeds, tmp_path):
    out = tmp_path / "out"
    shutil.copytree(two_seeds, out)
    rows = read_results(out)
    kept = [r for r in rows if r["config"]["seed"] == 0]
    missing = [r for r in rows if r["config"]["seed"] == 1]
    (out / "results.jsonl").write_text("".join(json.dumps(r) + "\n" for r in kept))  # as after seeds: 1
    for r in missing:
        shutil.rmtree(out / "runs" / r["run_dir"])
    lost = out / "runs" / missing[0]["run_dir"]
    lost.mkdir()
    (lost / "stale.txt").write_text("a run killed after its files were written, before it was recorded")
    ran: list[dict] = []
    table = run_sweep(sweep_from_dict(TINY), out, workers=1, progress=False, after_each=ran.append)
    assert sorted(r["run_id"] for r in ran) == sorted(r["run_id"] for r in missing)
    assert _without_timing(_table(table)) == _without_timing(_table(two_seeds / "results.csv"))
    assert (lost / "summary.json").exists() and not (lost / "stale.txt").exists()
    assert sorted(os.listdir(out / "runs")) == sorted(r["run_dir"] for r in rows)


def _as_before_readable_folders(folder: Path) -> None:
    """A sweep folder as silenv wrote it before runs had readable folder names: runs/<run_id>, no run_dir."""
    rows = read_results(folder)
    for r in rows:
        (folder / "runs" / r.pop("run_dir")).rename(folder / "runs" / r["run_id"])
    (folder / "results.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    sweep = json.loads((folder / "sweep.json").read_text())
    for run in sweep["runs"]:
        del run["run_dir"]
    (folder / "sweep.json").write_text(json.dumps(sweep))
    table = _table(folder / "results.csv")
    with (folder / "results.csv").open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=[c for c in table[0] if c != "run_dir"], extrasaction="ignore")
        writer.writeheader()
        writer.writerows(table)


def test_an_older_sweep_folder_still_plots_links_its_runs_and_resumes(two_seeds, tmp_path):
    old = tmp_path / "old"
    shutil.copytree(two_seeds, old)
    _as_before_readable_folders(old)
    written = plot_sweep(old / "results.csv")
    assert written.notes == [] and {"angles_0", "angles_1"} <= set(written)
    hrefs = _hrefs(written["html"].read_text())
    assert len(hrefs) == 8 and all((old / h).is_file() for h in hrefs)
    assert {Path(h).parent.name for h in hrefs} == {r["run_id"] for r in read_results(old)}
    ran: list[dict] = []
    table = _table(run_sweep(sweep_from_dict({**TINY, "seeds": 3}), old, workers=1, progress=False,
                             after_each=ran.append))
    assert len(ran) == 4 and {r["config"]["seed"] for r in ran} == {2}  # the older runs are not repeated
    for r in table:
        if r["config.seed"] == "2":
            assert r["run_dir"].endswith(f"-seed2-{r['run_id'][:8]}")
        else:  # recorded before: where its files are
            assert r["run_dir"] == r["run_id"]
        assert (old / "runs" / r["run_dir"] / "summary.json").exists()


def test_plot_of_a_table_copied_alone_says_what_it_could_not_draw(two_seeds, tmp_path, capsys):
    (tmp_path / "alone").mkdir()
    shutil.copy(two_seeds / "results.csv", tmp_path / "alone" / "results.csv")
    assert main(["plot", str(tmp_path / "alone" / "results.csv")]) == 0
    err = capsys.readouterr().err
    report = (tmp_path / "alone" / "report.md").read_text()
    assert report.startswith("# hand flexion; body / arm-raise: hierarchical-greedy; random-search\n")
    for said in ("title: sweep.json was not found next to this table",
                 "angle plots of hand flexion; body / arm-raise: they need the runs' metrics.csv under runs/",
                 "run pages: no report.html under runs/ next to this table"):
        assert f"silenv plot: not shown: {said}" in err and said in report
    assert not list((tmp_path / "alone").glob("angles_*.png"))


def test_a_run_whose_network_was_trained_again_runs_again_and_only_it(tmp_path):
    """Training a network again into its folder changes what a sweep's ``learned:`` runs would give: resumed, the
    sweep repeats those runs (saying which files changed) and no other, and the table keeps one row per run."""
    import warnings

    from silenv.core.exceptions import SilenvWarning
    from silenv.learning.proposal import train_proposal

    def train(seed: int) -> None:
        train_proposal(tmp_path / "net", cameras=1, resolution="40x30", steps=2, batch=8, eval_pairs=8, seed=seed,
                       threads=1, progress=False, overwrite=True)

    train(0)
    data = {"name": "retrained", "base": {"frames": 2, "resolution": "40x30", "cameras": 1, "scene": "hand",
                                          "sequence": "flexion", "renders_per_frame": 45},
            "grid": {"optimizer": ["learned:net", "hierarchical-greedy"]}, "seeds": 1}
    sweep = sweep_from_dict(data, tmp_path)
    out = tmp_path / "out"
    first: list[dict] = []
    run_sweep(sweep, out, workers=1, progress=False, after_each=first.append)
    assert len(first) == 2 and all(r["status"] == "done" for r in first)
    learned = next(r for r in first if r["config"]["optimizer"].startswith("learned:"))
    assert learned["inputs"] and "inputs" not in next(r for r in first if r is not learned)
    again: list[dict] = []
    with warnings.catch_warnings():
        warnings.simplefilter("error", SilenvWarning)  # nothing changed: no warning, nothing run
        run_sweep(sweep_from_dict(data, tmp_path), out, workers=1, progress=False, after_each=again.append)
    assert again == []
    train(1)
    changed = (r"of the recorded runs, 1 read files that have changed since they ran \(or that silenv counts now and "
               r"did not then\): they run again \(changed: \S*/net/proposal.json, \S*/net/proposal.pt\)$")
    with pytest.warns(SilenvWarning, match=changed):
        table = run_sweep(sweep_from_dict(data, tmp_path), out, workers=1, progress=False, after_each=again.append)
    assert [r["run_id"] for r in again] == [learned["run_id"]] and again[0]["inputs"] != learned["inputs"]
    kept = json.loads((out / "inputs" / f"{learned['inputs']}.json").read_text())  # what the old digest stood for
    assert sorted(Path(p).name for p in kept) == ["proposal.json", "proposal.pt"] and all(kept.values())
    assert sorted(r["run_id"] for r in _table(table)) == sorted(r["run_id"] for r in first)
    rerun: list[dict] = []
    run_sweep(sweep_from_dict(data, tmp_path), out, workers=1, progress=False, after_each=rerun.append)
    assert rerun == []  # the new record is current
    train(2)
    shutil.rmtree(out / "inputs")  # as a folder recorded by an older silenv: what changed is not known
    with pytest.warns(SilenvWarning, match=r"they run again \(the files they read: \S*/net/proposal.json, "):
        run_sweep(sweep_from_dict(data, tmp_path), out, workers=1, progress=False)


def test_the_files_a_run_reads_are_its_network_recording_and_real_input(tmp_path):
    """What a sweep counts as a run's files and when their digest changes: contents and names, not hidden files."""
    from silenv.experiments.sweep import input_digest, run_inputs

    masks = tmp_path / "masks"
    (masks / "side").mkdir(parents=True)
    for name in ("b.png", "a.png", "side/c.png"):
        (masks / name).write_bytes(name.encode())
    bvh = tmp_path / "walk.bvh"
    bvh.write_text("HIERARCHY")
    video = RunConfig(sequence=f"masks:{masks}")
    assert run_inputs(video) == [masks / "a.png", masks / "b.png", masks / "side" / "c.png"]
    assert run_inputs(RunConfig(scene="body", sequence=f"bvh:{bvh}")) == [bvh]
    assert run_inputs(RunConfig(optimizer=f"learned:{tmp_path / 'net'}")) == [tmp_path / "net" / "proposal.json",
                                                                             tmp_path / "net" / "proposal.pt"]
    assert run_inputs(RunConfig(optimizer=f"sb3:{tmp_path / 'p'}")) == [tmp_path / "p" / "policy.json",
                                                                       tmp_path / "p" / "model.zip"]
    assert run_inputs(RunConfig()) == [] and input_digest(RunConfig()) is None
    assert run_inputs(RunConfig(sequence="video:0")) == []  # a live camera
    before = input_digest(video)
    (masks / ".DS_Store").write_text("a file manager's")
    assert input_digest(video) == before
    (masks / "a.png").rename(masks / "z.png")  # the same contents under other names: other frames
    assert input_digest(video) != before
    config = RunConfig(scene="body", sequence=f"bvh:{bvh}")
    before = input_digest(config)
    assert input_digest(config) == before
    bvh.write_text("HIERARCHY\n")
    assert input_digest(config) != before
    scene = tmp_path / "my_hand.json"
    shutil.copy(resources.files("silenv.scenes") / "hand.xml", tmp_path / "my_hand.xml")
    scene.write_text('{"mjcf": "my_hand.xml"}')
    config = RunConfig(scene=str(scene))
    assert run_inputs(config) == [scene, tmp_path / "my_hand.xml"]  # the description and the MJCF it names
    before = input_digest(config)
    (tmp_path / "my_hand.xml").write_text((tmp_path / "my_hand.xml").read_text() + "\n")
    assert input_digest(config) != before


def test_a_run_is_current_only_while_its_last_record_read_the_files_it_reads_now(tmp_path, monkeypatch):
    """Changed, run again and failed, then changed back: the last record (the failure) is what the folder and table
    hold, so the run runs again rather than the first record coming back; a sweep naming no mask folder is refused."""
    import silenv.experiments.sweep as sweep_module
    from silenv.core.exceptions import SilenvWarning

    bvh = tmp_path / "walk.bvh"
    bvh.write_text("one")
    statuses = iter(["done", "failed", "done"])
    monkeypatch.setattr(sweep_module, "run_one", lambda spec, folder: {
        "run_id": spec["run_id"], "run_dir": spec["run_dir"], "labels": spec["labels"], "config": spec["config"],
        "inputs": spec["inputs"], "status": next(statuses), "message": ""})
    data = {"name": "files", "base": {"scene": "body", "sequence": f"bvh:{bvh}"}, "grid": {"cameras": [1]}}
    ran: list[dict] = []
    run_sweep(sweep_from_dict(data), tmp_path / "out", workers=1, progress=False, after_each=ran.append)
    bvh.write_text("two")
    with pytest.warns(SilenvWarning, match="walk.bvh"):
        run_sweep(sweep_from_dict(data), tmp_path / "out", workers=1, progress=False, after_each=ran.append)
    bvh.write_text("one")
    with pytest.warns(SilenvWarning):
        table = run_sweep(sweep_from_dict(data), tmp_path / "out", workers=1, progress=False, after_each=ran.append)
    assert [r["status"] for r in ran] == ["done", "failed", "done"]
    assert ran[0]["inputs"] == ran[2]["inputs"] != ran[1]["inputs"]
    assert [r["status"] for r in _table(table)] == ["done"]
    assert results_table(sweep_from_dict(data), read_results(tmp_path / "out"))[0]["status"] == "done"
    with pytest.raises(InputError, match=r"sequence 'masks:' names no folder; give masks:FOLDER"):
        sweep_from_dict({"grid": {"sequence": ["masks:"]}})


def test_a_mask_folder_the_reader_finds_no_images_in_is_refused_when_the_sweep_loads(tmp_path):
    empty = tmp_path / "masks"
    (empty / "cam0").mkdir(parents=True)
    (empty / "notes.txt").write_text("no images")
    data = {"grid": {"optimizer": ["random-search"], "sequence": ["masks:masks"]}, "seeds": [3]}
    with pytest.raises(InputError, match=r"the run \(optimizer random-search; sequence masks:masks; seed 3\): camera "
                                         r"folder\(s\) cam0 of .*masks hold no images"):
        sweep_from_dict(data, folder=tmp_path)
    for name in ("0.png", "1.png"):
        cv2.imwrite(str(empty / "cam0" / name), np.zeros((12, 16), np.uint8))
    (empty / "cam1").mkdir()
    cv2.imwrite(str(empty / "cam1" / "0.png"), np.zeros((12, 16), np.uint8))
    with pytest.raises(InputError, match=r"seed 3\): the camera folders of .*masks hold different numbers of images "
                                         r"\(cam0 2, cam1 1\)"):
        sweep_from_dict(data, folder=tmp_path)
    shutil.rmtree(empty / "cam0")
    shutil.rmtree(empty / "cam1")
    with pytest.raises(InputError, match=r"masks holds no images \(.png, .jpg, .jpeg\) and no camera sub-folders"):
        sweep_from_dict(data, folder=tmp_path)


def test_a_link_pointed_at_another_network_is_the_same_run_with_other_files(tmp_path):
    """``learned:latest`` where ``latest`` links to one training and then another: the sweep resumes (the run's
    setting keeps the link, not its target) and runs that run again, as for a network trained into the folder."""
    from silenv.core.exceptions import SilenvWarning
    from silenv.learning.proposal import train_proposal

    for seed, name in enumerate(("first", "second")):
        train_proposal(tmp_path / name, cameras=1, resolution="40x30", steps=2, batch=8, eval_pairs=8, seed=seed,
                       threads=1, progress=False)
    (tmp_path / "latest").symlink_to("first")
    data = {"base": {"frames": 2, "resolution": "40x30", "cameras": 1, "scene": "hand", "sequence": "flexion",
                     "renders_per_frame": 45}, "grid": {"optimizer": ["learned:latest"]}}
    ran: list[dict] = []
    run_sweep(sweep_from_dict(data, tmp_path), tmp_path / "out", workers=1, progress=False, after_each=ran.append)
    assert ran[0]["config"]["optimizer"] == f"learned:{tmp_path / 'latest'}"
    (tmp_path / "latest").unlink()
    (tmp_path / "latest").symlink_to("second")
    with pytest.warns(SilenvWarning, match="1 read files that have changed"):
        run_sweep(sweep_from_dict(data, tmp_path), tmp_path / "out", workers=1, progress=False, after_each=ran.append)
    assert len(ran) == 2 and ran[0]["run_id"] == ran[1]["run_id"] and ran[0]["inputs"] != ran[1]["inputs"]


def test_files_a_sweep_cannot_use_are_refused_before_any_run(tmp_path):
    """A calibration or scene file that is not there, a network without its weights, a pipe where a network's
    weights belong: refused when the sweep loads (not hanging on the pipe), saying which file and what to do, so
    no record is lost."""
    base = {"frames": 2, "resolution": "40x30", "scene": "hand", "sequence": "flexion"}
    with pytest.raises(InputError, match=r"calibration file .*calib.yaml does not exist .*sweep file's folder"):
        sweep_from_dict({"base": {**base, "cameras": "calib.yaml"}, "grid": {"frames": [2]}}, tmp_path)
    with pytest.raises(InputError, match=r"scene file .*mine.xml does not exist"):
        sweep_from_dict({"base": base, "grid": {"scene": ["mine.xml"]}}, tmp_path)
    (tmp_path / "mine.xml").write_text('<mujoco><asset><mesh name="m" file="gone.obj"/></asset><worldbody><body>'
                                       '<joint type="hinge"/><geom type="mesh" mesh="m"/></body></worldbody></mujoco>')
    with pytest.raises(InputError, match=r"the run \(scene mine.xml; seed 0\): could not load MJCF .*mine.xml: .*"
                                         r"gone.obj.*; check that the files it names \(includes, meshes, textures\)"):
        sweep_from_dict({"base": base, "grid": {"scene": ["mine.xml"]}}, tmp_path)
    net = tmp_path / "net"
    net.mkdir()
    (net / "proposal.json").write_text("{}")
    with pytest.raises(InputError, match=r"holds proposal.json but not the network's weights .*--overwrite"):
        sweep_from_dict({"base": {**base, "cameras": 1}, "grid": {"optimizer": ["learned:net"]}}, tmp_path)
    os.mkfifo(net / "proposal.pt")  # (hashing it would block)
    with pytest.raises(InputError, match=r"not the network's weights \(proposal.pt\)"):
        sweep_from_dict({"base": {**base, "cameras": 1}, "grid": {"optimizer": ["learned:net"]}}, tmp_path)


def test_a_sweep_whose_every_run_failed_leaves_no_report_of_older_results(tmp_path, capsys):
    """Every run failed: ``silenv plot`` says there is nothing to plot (no traceback), and ``silenv compare``
    removes a report an earlier sweep into the folder wrote, rather than leaving its results on show."""
    sweep_file = tmp_path / "s.yaml"
    sweep_file.write_text("base: {frames: 2, resolution: 40x30, cameras: 1, scene: hand, sequence: flexion}\n"
                          "grid: {renders_per_frame: [60, 80]}\n")
    out = tmp_path / "out"
    assert main(["compare", str(sweep_file), "--out", str(out), "--workers", "1", "--quiet"]) == 0
    report = {"report.md", "report.html", "accuracy_vs_renders_per_frame.png", "accuracy_vs_speed.png", "angles_0.png"}
    assert report <= {p.name for p in out.iterdir()}
    (out / "overlays").mkdir(exist_ok=True)
    (out / "overlays" / "row-0.html").write_text("an earlier sweep's overlay page")
    sweep_file.write_text(sweep_file.read_text().replace("[60, 80]", "[60, 80, 20]"))  # a greedy search cannot take 20
    rows = [json.loads(line) for line in (out / "results.jsonl").read_text().splitlines()]
    (out / "results.jsonl").write_text("".join(json.dumps({**r, "status": "failed", "message": "x"}) + "\n"
                                               for r in rows))
    assert main(["compare", str(sweep_file), "--out", str(out), "--workers", "1", "--quiet", "--no-plots"]) == 2
    assert not report & {p.name for p in out.iterdir()} and not (out / "overlays").exists()  # --no-plots too
    captured = capsys.readouterr()
    printed = captured.out
    assert "3 of 3 runs failed" in captured.err and "the first, renders_per_frame 60; seed 0: x" in captured.err
    assert "removed the earlier report (" in printed and "and 3 more): no run finished" in printed
    assert "ran 1 of the 3 runs (2 recorded already)" in printed
    with pytest.raises(SystemExit) as stop:
        main(["plot", str(out / "results.csv")])
    assert stop.value.code == 2 and "holds no finished run to plot (3 failed" in capsys.readouterr().err


def test_paths_follow_links_in_their_folders_but_not_in_their_last_part(tmp_path):
    """As the system reads ``link/../net`` (the link followed, then up), and ``latest`` kept as given (re-pointed,
    it is the same setting); a camera's name may hold a ``/`` (MuJoCo's attached models), a scene path always."""
    from silenv.tracking.config import absolute_path, names_file

    (tmp_path / "real" / "proj").mkdir(parents=True)
    (tmp_path / "real" / "net").mkdir()
    (tmp_path / "link").symlink_to(tmp_path / "real" / "proj")
    (tmp_path / "latest").symlink_to(tmp_path / "real" / "net")
    assert absolute_path(tmp_path / "link" / ".." / "net") == str(tmp_path / "real" / "net")
    assert absolute_path(tmp_path / "latest") == str(tmp_path / "latest")
    assert RunConfig(optimizer=f"learned:{tmp_path / 'link' / '..' / 'net'}").optimizer == \
        f"learned:{tmp_path / 'real' / 'net'}"
    assert RunConfig(cameras="rig/front").cameras == "rig/front"
    assert names_file("scene", "models/arm") and names_file("cameras", "calib/cams.yaml")
    assert not names_file("cameras", "rig/front") and not names_file("scene", "hand")


def test_a_shipped_network_hidden_by_a_folder_in_the_working_folder_is_refused(tmp_path, monkeypatch):
    """A sweep's ``learned:hand`` with no folder ``hand`` beside the sweep file is the shipped network; one in the
    working folder would be taken instead, so the sweep refuses to load rather than run another network."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "sweeps").mkdir()
    base = {"frames": 2, "resolution": "80x60", "cameras": 2, "scene": "hand", "sequence": "flexion"}
    data = {"base": base, "grid": {"optimizer": ["learned:hand"]}}
    assert sweep_from_dict(data, tmp_path / "sweeps").runs[0].config.optimizer == "learned:hand"
    (tmp_path / "hand").mkdir()
    with pytest.raises(OptionError, match=r"optimizer names the shipped network hand, but the working folder holds "
                                          r".*hand, which a run would take instead: run the sweep from another folder"):
        sweep_from_dict(data, tmp_path / "sweeps")
    (tmp_path / "hand-recovery").mkdir()
    guess = {"base": {**base, "recovery": True, "recovery_guess": "learned:hand-recovery"}, "grid": {"frames": [2]}}
    with pytest.raises(OptionError, match=r"recovery_guess names the shipped network hand-recovery, but"):
        sweep_from_dict(guess, tmp_path / "sweeps")
    from silenv.learning.proposal import SHIPPED

    (tmp_path / "sweeps" / "hand").symlink_to(SHIPPED / "hand")  # beside the sweep file: taken from there
    assert sweep_from_dict(data, tmp_path / "sweeps").runs[0].config.optimizer.endswith("sweeps/hand")


def test_a_run_that_fails_leaves_no_folder_of_an_earlier_run(tmp_path):
    """Run again (its files changed) and failed: its folder, which held the earlier run's report and figures, is
    removed, so nothing under runs/ shows results its record no longer gives."""
    from silenv.experiments.sweep import run_one

    bvh = tmp_path / "walk.bvh"
    bvh.write_text("not a BVH file")
    config = RunConfig(scene="body", sequence=f"bvh:{bvh}")
    earlier = tmp_path / "out" / "runs" / "greedy-body-walk-seed0-0123abcd"
    earlier.mkdir(parents=True)
    (earlier / "summary.json").write_text('{"iou_mean": 0.9}')
    row = run_one({"run_id": "0123abcd" * 2, "run_dir": earlier.name, "labels": {"seed": "0"},
                   "config": config.to_dict()}, str(tmp_path / "out"))
    assert row["status"] == "failed" and row["message"]
    assert not earlier.exists()


def test_a_scene_description_of_the_wrong_kind_is_refused_when_the_sweep_loads(tmp_path):
    """An entry of the wrong type in a description (``image_size: 5``) names the run, rather than a traceback."""
    shutil.copy(resources.files("silenv.scenes") / "hand.xml", tmp_path / "arm.xml")
    description = json.loads((resources.files("silenv.scenes") / "hand.json").read_text())
    (tmp_path / "arm.json").write_text(json.dumps({**description, "mjcf": "arm.xml", "image_size": 5}))
    with pytest.raises(InputError, match=r"the run \(scene arm.json; seed 0\): the scene .*arm.json does not load: "
                                         r"TypeError: "):
        sweep_from_dict({"base": {"sequence": "static"}, "grid": {"scene": ["arm.json"]}}, tmp_path)
