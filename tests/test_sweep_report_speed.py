"""The accuracy-against-speed figure and the best-at-each-speed (Pareto) table of a sweep's report."""

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
import pytest

from silenv.experiments.sweep_report import load_table, pareto_table, plot_sweep

PNG = b"\x89PNG\r\n\x1a\n"
# per motion, each method at a budget: (optimizer, renders per frame, mean frames per second, mean joint error);
# every point has two seeds, one below and one above its mean
POINTS = {
    ("hand", "flexion"): [
        ("random-search", 40, 20.0, 10.0),
        ("random-search", 80, 10.0, 6.0),
        ("cma-es", 40, 20.0, 12.0),  # as fast as random-search at 40 and worse: beaten
        ("cma-es", 80, 5.0, 7.0),  # slower and worse than random-search at 80: beaten
        ("hierarchical-greedy", 40, 10.0, 6.0),  # ties random-search at 80 in both: both kept
        ("hierarchical-greedy", 80, 4.0, 3.0),  # the slowest and the best
    ],
    ("body", "arm-raise"): [  # a front of its own: the hand's points do not beat these, nor these the hand's
        ("random-search", 40, 100.0, 1.0),
        ("cma-es", 40, 50.0, 0.5),
        ("random-search", 80, 30.0, 2.0),  # beaten by both
    ],
}
FRONT = [
    ("hand / flexion", "random-search", 40, 20.0, 10.0),
    ("hand / flexion", "random-search", 80, 10.0, 6.0),
    ("hand / flexion", "hierarchical-greedy", 40, 10.0, 6.0),
    ("hand / flexion", "hierarchical-greedy", 80, 4.0, 3.0),
    ("body / arm-raise", "random-search", 40, 100.0, 1.0),
    ("body / arm-raise", "cma-es", 40, 50.0, 0.5),
]
COLUMNS = ["case", "method", "renders per frame", "frames/s", "joint error (mm)"]
# the front as the report shows it: speeds and errors to 3 significant figures, as in the sweep table
FRONT_SHOWN = {
    "hand / flexion": ["| random-search | 40 | 20.0 | 10.0 |", "| random-search | 80 | 10.0 | 6.00 |",
                       "| hierarchical-greedy | 40 | 10.0 | 6.00 |", "| hierarchical-greedy | 80 | 4.00 | 3.00 |"],
    "body / arm-raise": ["| random-search | 40 | 100 | 1.00 |", "| cma-es | 40 | 50.0 | 0.500 |"],
}


def _rows(points: dict = POINTS, seeds: int = 2) -> list[dict]:
    rows = []
    for (scene, sequence), entries in points.items():
        for optimizer, budget, speed, error in entries:
            for seed in range(seeds):
                sign = (-1, 1)[seed % 2] if seeds > 1 else 0
                rows.append({
                    "run_id": f"{scene}-{optimizer}-{budget}-{seed}", "status": "done", "message": "",
                    "config.scene": scene, "config.sequence": sequence, "config.optimizer": optimizer,
                    "config.preset": "", "config.seed": seed, "config.renders_per_frame": budget,
                    "config.fps": 25.0, "config.speed": 1.0, "frames_per_second": speed + sign * 1.0,
                    "mean_joint_error_mm": error + sign * 0.5, "mean_moving_dof_error_deg": error / 2,
                    "mean_iou": 0.9, "moving_dofs": "",
                })
    return rows


def _write(folder: Path, rows: list[dict], drop: tuple[str, ...] = ()) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "results.csv"
    pd.DataFrame(rows).drop(columns=list(drop)).to_csv(path, index=False)
    return path


def _front(table: pd.DataFrame) -> list[tuple]:
    return [tuple(row) for row in table.itertuples(index=False)]


def test_the_best_at_each_speed_are_the_rows_no_other_beats_in_both_fastest_first(tmp_path):
    table = pareto_table(load_table(_write(tmp_path, _rows())))
    assert list(table.columns) == COLUMNS
    assert _front(table) == FRONT


def test_without_a_varied_budget_the_table_has_no_budget_column_and_iou_counts_higher_as_better(tmp_path):
    points = {("hand", "flexion"): [("random-search", 40, 20.0, 0), ("cma-es", 40, 10.0, 0),
                                    ("pso", 40, 5.0, 0)]}
    rows = _rows(points)
    for row, iou in zip(rows, [0.5, 0.5, 0.8, 0.8, 0.7, 0.7], strict=True):
        row["mean_iou"] = iou
    table = pareto_table(load_table(_write(tmp_path, rows, drop=("mean_joint_error_mm", "mean_moving_dof_error_deg"))))
    # pso is slower than cma-es and has a lower IoU: beaten
    assert list(table.columns) == ["case", "method", "frames/s", "IoU"]
    assert _front(table) == [("hand / flexion", "random-search", 20.0, 0.5), ("hand / flexion", "cma-es", 10.0, 0.8)]


def test_the_report_has_the_speed_figure_and_the_table_under_its_heading(tmp_path, monkeypatch):
    figures = []
    close = plt.close
    monkeypatch.setattr(plt, "close", lambda fig=None: figures.append(fig))  # keep the figures to look at
    try:
        written = plot_sweep(_write(tmp_path / "sweep", _rows()), tmp_path / "plots", title="speed")
    finally:
        monkeypatch.undo()
    speed_figures = [f for f in figures if f._suptitle is not None and f._suptitle.get_text().startswith(
        "accuracy vs speed")]
    try:
        plots = tmp_path / "plots"
        assert written["vs_speed"] == plots / "accuracy_vs_speed.png"
        assert written["vs_speed"].read_bytes()[:8] == PNG and written["vs_speed"].stat().st_size > 10_000
        assert len(speed_figures) == 1
        axes = speed_figures[0].axes
        assert [ax.get_title() for ax in axes] == ["hand / flexion", "body / arm-raise"]
        hand = axes[0]
        assert hand.get_xscale() == "log" and "lower is better" in hand.get_ylabel()
        assert [c.get_label() for c in hand.containers] == ["random-search", "cma-es", "hierarchical-greedy"]
        # the line of random-search runs from its fastest budget to its slowest, at the means over seeds
        line = hand.containers[0].lines[0]
        assert list(line.get_xdata()) == [10.0, 20.0] and list(line.get_ydata()) == [6.0, 10.0]
        assert sorted(t.get_text() for t in hand.texts if not t.get_text().startswith(" real")) == \
            ["40", "40", "40", "80", "80", "80"]
        dashed = [ln for ln in hand.lines if ln.get_linestyle() == "--"]
        assert len(dashed) == 1 and list(dashed[0].get_xdata()) == [25.0, 25.0]
        assert hand.get_xlim()[1] >= 25.0
        report = (plots / "report.md").read_text()
        assert "## Best at each speed" in report and "![accuracy_vs_speed](accuracy_vs_speed.png)" in report
        section = report.split("## Best at each speed")[1].split("![")[0]
        assert "no other row of its motion beats in both speed" in section
        # a table per motion under its name, without the case column
        for case in ("hand / flexion", "body / arm-raise"):
            part = section.split(f"### {case}\n")[1].split("###")[0]
            rows = [line for line in part.splitlines() if line.startswith("| ") and "---" not in line]
            assert rows[0] == "| " + " | ".join(COLUMNS[1:]) + " |"
            assert rows[1:] == FRONT_SHOWN[case]
        assert section.index("### hand / flexion") < section.index("### body / arm-raise")
        page = (plots / "report.html").read_text()
        assert "<h2>Best at each speed</h2>" in page and "<h3>body / arm-raise</h3>" in page
        assert page.split("<h2>Best at each speed</h2>")[1].count("<td>hierarchical-greedy</td>") == 2
    finally:
        for fig in figures:
            close(fig)


def test_an_old_table_without_speeds_still_plots_with_no_figure_or_table_and_old_files_go(tmp_path):
    plots = tmp_path / "plots"
    plots.mkdir()
    (plots / "accuracy_vs_speed.png").write_bytes(PNG)  # from an earlier table that had speeds
    written = plot_sweep(_write(tmp_path / "sweep", _rows(), drop=("frames_per_second",)), plots)
    assert "vs_speed" not in written and not (plots / "accuracy_vs_speed.png").exists()
    assert (plots / "accuracy_vs_renders_per_frame.png").exists()
    report = (plots / "report.md").read_text()
    assert "Best at each speed" not in report and "| hand / flexion | random-search | 40 | " in report
    assert "Best at each speed" not in (plots / "report.html").read_text()
    assert pareto_table(load_table(plots.parent / "sweep" / "results.csv")).empty


@pytest.mark.parametrize("speeds", [[np.nan, np.nan], "one method"])
def test_no_speed_figure_without_finite_speeds_or_with_a_single_method_and_budget(tmp_path, speeds):
    if speeds == "one method":
        rows = _rows({("hand", "flexion"): [("random-search", 40, 20.0, 10.0)]})
    else:
        rows = _rows({("hand", "flexion"): [("random-search", 40, 20.0, 10.0), ("cma-es", 40, 10.0, 5.0)]},
                     seeds=1)
        for row, speed in zip(rows, speeds, strict=True):
            row["frames_per_second"] = speed
    written = plot_sweep(_write(tmp_path / "sweep", rows), tmp_path / "plots")
    assert "vs_speed" not in written and not (tmp_path / "plots" / "accuracy_vs_speed.png").exists()


def test_a_swept_motion_speed_keeps_its_figure_beside_the_speed_figure(tmp_path):
    rows = _rows({("hand", "flexion"): [("random-search", 40, 20.0, 10.0), ("cma-es", 40, 10.0, 5.0)]}, seeds=1)
    rows += [{**row, "run_id": row["run_id"] + "-fast", "config.speed": 2.0} for row in rows]
    written = plot_sweep(_write(tmp_path / "sweep", rows), tmp_path / "plots")
    assert written["vs_motion_speed"].name == "accuracy_vs_motion_speed.png"
    assert written["vs_speed"].name == "accuracy_vs_speed.png"
    assert all(p.read_bytes()[:8] == PNG for p in (written["vs_motion_speed"], written["vs_speed"]))
