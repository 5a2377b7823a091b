"""The sweep's table on hand-made results.csv tables: its columns, significant figures, the best of each column
marked, rows sorted by the headline metric, links to the runs' pages, and what a table copied alone cannot show."""

import re
from pathlib import Path

import pandas as pd
import pytest

from silenv.cli import main
from silenv.experiments.sweep_report import load_table, markdown_table, plot_sweep, summary_table

# (scene, sequence, optimizer, renders per frame, cameras, joint error of each seed, IoU of each seed)
RUNS = [
    ("hand", "flexion", "random-search", 40, 1, (205.231, 266.329), (0.837, 0.843)),
    ("hand", "flexion", "random-search", 80, 1, (12.3, 12.34), (0.9996, 0.9996)),
    ("hand", "flexion", "cma-es", 40, 1, (30.0, 40.0), (0.9996, 0.9996)),  # ties the IoU above as shown: 1.00
    ("hand", "flexion", "cma-es", 80, 2, (0.00122, 0.00124), (0.5, 0.5)),
    ("body", "arm-raise", "random-search", 40, 1, (50.0, 60.0), (0.7, 0.8)),  # one row: nothing to rank
]
METRIC_COLUMNS = ["joint error (mm)", "IoU", "renders used"]


def _rows(runs: list = RUNS) -> list[dict]:
    rows = []
    for scene, sequence, optimizer, budget, cameras, errors, ious in runs:
        for seed, (error, iou) in enumerate(zip(errors, ious, strict=True)):
            rows.append({
                "run_id": f"{scene}{optimizer}{budget}{cameras}{seed}", "status": "done", "message": "",
                "config.scene": scene, "config.sequence": sequence, "config.optimizer": optimizer,
                "config.preset": "", "config.seed": seed, "config.renders_per_frame": budget,
                "config.cameras": cameras, "mean_joint_error_mm": error, "mean_iou": iou,
                "mean_renders_used": budget - 0.4, "moving_dofs": "",
            })
    return rows


def _write(folder: Path, rows: list[dict]) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "results.csv"
    pd.DataFrame(rows).to_csv(path, index=False)
    return path


def _cells(table: pd.DataFrame) -> list[tuple]:
    return [tuple(row) for row in table.itertuples(index=False)]


def test_the_table_has_method_and_each_varied_setting_in_columns_fixed_figures_and_best_first(tmp_path):
    table = summary_table(load_table(_write(tmp_path, _rows())))
    assert list(table.columns) == ["motion", "method", "renders per frame", "cameras", *METRIC_COLUMNS, "seeds"]
    # within a motion from the lowest joint error to the highest; the motions in the table's order; every mean to
    # 3 significant figures (0.9996 is 1.00, 1234.5 would be 1230) and its spread to the same places
    assert _cells(table) == [
        ("hand / flexion", "cma-es", "80", "2", "0.00123 ± 0.00001", "0.500 ± 0.000", "79.6 ± 0.0", 2),
        ("hand / flexion", "random-search", "80", "1", "12.3 ± 0.0", "1.00 ± 0.00", "79.6 ± 0.0", 2),
        ("hand / flexion", "cma-es", "40", "1", "35.0 ± 7.1", "1.00 ± 0.00", "39.6 ± 0.0", 2),
        ("hand / flexion", "random-search", "40", "1", "236 ± 43", "0.840 ± 0.004", "39.6 ± 0.0", 2),
        ("body / arm-raise", "random-search", "40", "1", "55.0 ± 7.1", "0.750 ± 0.071", "39.6 ± 0.0", 2),
    ]
    assert table.attrs["runs"][0] == [("0", "handcma-es8020"), ("1", "handcma-es8021")]


def test_the_sweep_files_labels_name_the_method_and_the_motion_and_a_table_without_them_names_the_settings(tmp_path):
    rows = _rows(RUNS[:3])
    for row in rows:
        row["label.method"] = "random, wide" if row["config.optimizer"] == "random-search" else ""
        row["label.motion"] = "7"  # a label that reads as a number stays text
    table = summary_table(load_table(_write(tmp_path / "labelled", rows)))
    assert [(m, n, b) for m, n, b, *_ in _cells(table)] == [
        ("7", "random, wide", "80"), ("7", "cma-es", "40"), ("7", "random, wide", "40")]
    plain = summary_table(load_table(_write(tmp_path / "plain", _rows(RUNS[:3]))))
    assert [(m, n) for m, n, *_ in _cells(plain)][0] == ("hand / flexion", "random-search")


def test_a_label_that_stands_for_several_settings_is_followed_by_them_and_na_is_a_name(tmp_path):
    rows = _rows(RUNS[:3])
    for row in rows:  # one label over two optimisers (another axis varied them); a motion named NA
        row["label.method"], row["label.motion"] = "tuned", "NA"
    table = load_table(_write(tmp_path, rows))
    assert sorted(set(table["method"])) == ["tuned (cma-es)", "tuned (random-search)"]
    assert set(table["case"]) == {"NA"}
    assert {m for _, m, *_ in _cells(summary_table(table))} == {"tuned (cma-es)", "tuned (random-search)"}


def test_the_best_of_each_column_is_marked_per_motion_ties_both_higher_iou_and_budgets_unranked(tmp_path):
    table = summary_table(load_table(_write(tmp_path, _rows())))
    # the lowest joint error, the two highest IoUs as shown (1.00); renders used and the one-row motion: none
    assert table.attrs["best"] == {(0, "joint error (mm)"), (1, "IoU"), (2, "IoU")}
    lines = markdown_table(table).splitlines()
    assert lines[2].startswith("| hand / flexion | cma-es | 80 | 2 | **0.00123 ± 0.00001** | 0.500 ± 0.000 |")
    assert "| **1.00 ± 0.00** |" in lines[3] and "| **1.00 ± 0.00** |" in lines[4]
    assert "**" not in lines[5] + lines[6]


def test_a_column_where_every_row_of_a_motion_shows_the_same_marks_none(tmp_path):
    rows = [{**row, "tracking_loss_rate": 0.0} for row in _rows()]
    table = summary_table(load_table(_write(tmp_path, rows)))
    assert set(table["frames lost (share)"]) == {"0.00 ± 0.00"}
    assert not [cell for cell in table.attrs["best"] if cell[1] == "frames lost (share)"]
    assert (0, "joint error (mm)") in table.attrs["best"]


def test_iou_heads_the_sort_highest_first_where_the_table_has_no_error(tmp_path):
    rows = [{k: v for k, v in row.items() if k != "mean_joint_error_mm"} for row in _rows()]
    table = summary_table(load_table(_write(tmp_path, rows)))
    assert list(table["IoU"][:4]) == ["1.00 ± 0.00", "1.00 ± 0.00", "0.840 ± 0.004", "0.500 ± 0.000"]


def test_one_seed_has_no_spread(tmp_path):
    rows = [row for row in _rows() if row["config.seed"] == 0]
    table = summary_table(load_table(_write(tmp_path, rows)))
    assert table["joint error (mm)"][0] == "0.00122 ± n/a" and set(table["seeds"]) == {1}


def _hrefs(page: str) -> list[str]:
    return re.findall(r'<a href="([^"]+)">seed \d+</a>', page)


@pytest.mark.parametrize("out", ["same folder", "elsewhere"])
def test_each_row_links_each_seeds_run_page_relatively_and_an_older_table_links_by_run_id(tmp_path, out):
    rows = _rows()
    for row in rows:
        row["run_dir"] = f"{row['config.optimizer']}-{row['config.renders_per_frame']}-seed{row['config.seed']}-" \
                         f"{row['run_id']}"
    sweep = tmp_path / "sweep"
    table = _write(sweep, rows)
    for row in rows[:4]:  # the first two cells' runs have pages, the others none
        (sweep / "runs" / row["run_dir"]).mkdir(parents=True)
        (sweep / "runs" / row["run_dir"] / "report.html").write_text("a run's page")
    report = sweep if out == "same folder" else tmp_path / "elsewhere" / "plots"
    written = plot_sweep(table, report)
    page = written["html"].read_text()
    hrefs = _hrefs(page)
    assert len(hrefs) == 4 and all((report / h).resolve().is_file() for h in hrefs)
    assert all(not Path(h).is_absolute() for h in hrefs)
    random_40 = next(line for line in page.split("<tr>") if "<td>random-search</td><td>40</td><td>1</td>" in line
                     and "hand" in line)
    assert _hrefs(random_40) == [h for h in hrefs if "random-search-40" in h]  # both seeds of one cell
    assert f"run pages: no report.html under runs/ next to this table ({sweep}) for 6 of the 10 runs" in page
    md = written["markdown"].read_text()
    assert all(f"({h})" in md for h in hrefs)
    results = re.search(r"<a href='([^']+)'>results.csv</a>", page)
    assert results and (report / results.group(1)).resolve() == table.resolve()
    # a table from before readable folder names: no run_dir column, the runs under runs/<run_id>
    old = tmp_path / "old"
    old_table = _write(old, [{k: v for k, v in row.items() if k != "run_dir"} for row in _rows()])
    for row in _rows():
        (old / "runs" / row["run_id"]).mkdir(parents=True)
        (old / "runs" / row["run_id"] / "report.html").write_text("a run's page")
    old_page = plot_sweep(old_table)["html"].read_text()
    assert len(_hrefs(old_page)) == 10 and all((old / h).is_file() for h in _hrefs(old_page))
    assert "run pages" not in old_page


def test_a_table_copied_alone_gets_a_title_and_says_what_it_could_not_show(tmp_path, capsys):
    table = _write(tmp_path / "copied", _rows())
    assert main(["plot", str(table)]) == 0
    err = capsys.readouterr().err
    report = (tmp_path / "copied" / "report.md").read_text()
    title = report.splitlines()[0]
    assert title == "# hand / flexion; body / arm-raise: random-search; cma-es"
    for said in ("sweep.json was not found next to this table",
                 "angle plots of hand / flexion; body / arm-raise: they need the runs' metrics.csv under runs/, "
                 "not found next to this table",
                 "run pages: no report.html under runs/ next to this table ("):
        assert f"silenv plot: not shown: title: {said}" in err or f"silenv plot: not shown: {said}" in err
        assert said in report and said in (tmp_path / "copied" / "report.html").read_text().replace("&#x27;", "'")
    # no frames per second in this table, though it compares four methods at a budget
    assert "accuracy_vs_speed.png (accuracy against frames per second): the table has no frames_per_second " \
           "column" in err
    assert "the runs column links" not in report


def test_a_sweep_json_beside_the_table_names_the_report_and_nothing_is_said_about_the_title(tmp_path):
    table = _write(tmp_path, _rows())
    (tmp_path / "sweep.json").write_text('{"name": "budgets", "axes": [], "runs": []}')
    written = plot_sweep(table)
    assert written["markdown"].read_text().startswith("# budgets\n")
    assert not [n for n in written.notes if "sweep.json" in n]


def test_a_setting_left_unset_on_some_runs_reads_none_not_nan(tmp_path):
    rows = [{"run_id": f"r{seed}{guess[:3]}", "status": "done", "config.scene": "hand", "config.sequence": "random",
             "config.optimizer": "hierarchical-greedy", "config.seed": seed, "config.recovery_guess": guess,
             "mean_iou": 0.9, "mean_joint_error_mm": 5.0}
            for seed in (0, 1) for guess in ("learned:hand-recovery", "")]  # "": unset, an empty cell
    pd.DataFrame(rows).to_csv(tmp_path / "results.csv", index=False)
    table = summary_table(load_table(tmp_path / "results.csv"))
    assert list(table["recovery_guess"]) == ["learned:hand-recovery", "none"]
    assert "nan" not in markdown_table(table)
