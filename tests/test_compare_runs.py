"""silenv report RUN [RUN ...] --out DIR: one page overlaying runs of one sequence, end to end on small
runs, and the runs it refuses, each with one clear line."""

import json
import re
import shutil

import pytest
from plotly.offline import get_plotlyjs

from silenv.cli import main
from silenv.experiments.sweep import run_sweep, sweep_from_dict
from silenv.output.compare_runs import compare_runs
from silenv.output.interactive import RunSeries

FRAMES = 10


def _track(out, *flags):
    assert main(["track", "--frames", str(FRAMES), "--quiet", "--out", str(out), *flags]) == 0
    return out


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """Two runs of the main job's sequence that differ in their budget, with videos."""
    root = tmp_path_factory.mktemp("compare")
    return _track(root / "greedy-60", "--budget", "60"), _track(root / "greedy-120", "--budget", "120")


@pytest.fixture(scope="module")
def comparison(runs, tmp_path_factory):
    out = tmp_path_factory.mktemp("report") / "both"
    assert main(["report", str(runs[0]), str(runs[1]), "--out", str(out)]) == 0
    return out, (out / "report.html").read_text()


def _data(page):
    return json.loads(re.search(r'<script id="chart-data" type="application/json">(.*?)</script>', page, re.S)
                      .group(1))


def _table_after(page, heading):
    section = page[page.index(f"<h2>{heading}</h2>"):]
    return section[:section.index("</table>")]


def test_the_page_overlays_the_runs_one_trace_each(runs, comparison):
    out, page = comparison
    data = _data(page)
    assert data["frames"] == list(range(FRAMES)) and data["fps"] == 25.0
    charts = {c["id"]: c for c in data["charts"]}
    error = charts["chart-error"]["traces"]
    assert [t["name"] for t in error] == ["greedy-60", "greedy-120"]
    for k, run in enumerate(runs):
        assert error[k]["y"] == pytest.approx(RunSeries.read(run).columns["pixel_error"].tolist())
    iou = charts["chart-iou"]["traces"]
    assert [t["name"] for t in iou if t["visible"] is True] == ["greedy-60", "greedy-120"]
    assert {t["name"] for t in iou} >= {"greedy-60 \u00b7 front", "greedy-120 \u00b7 side"}  # per camera, hidden
    dof = next(c for c in data["charts"] if c["layout"]["title"]["text"] == "index_flex1 [deg]")
    assert [t["name"] for t in dof["traces"]] == ["true", "greedy-60", "greedy-120"]
    assert all(len(t["x"]) == len(t["y"]) == FRAMES for c in data["charts"] for t in c["traces"])


def test_the_page_is_self_contained_with_the_videos_copied_beside_it(comparison, tmp_path):
    out, page = comparison
    assert re.findall(r"<script\b[^>]*\bsrc=", page) == [] and page.count(get_plotlyjs()[:2000]) == 1
    markup = re.sub(r"<script\b[^>]*>.*?</script>", "", page, flags=re.S)
    assert not re.search(r"(src|href)=\"(https?:)?//", markup)
    videos = re.findall(r'<video id="video-(\d)" data-fps="25" [^>]*src="([^"]+)"', page)
    assert videos == [("1", "video-1.mp4"), ("2", "video-2.mp4")]
    copied = shutil.copytree(out, tmp_path / "elsewhere")  # the folder alone still has everything
    assert all((copied / name).stat().st_size > 1000 for _, name in videos)
    assert 'id="frame-slider"' in page and 'id="play-all"' in page


def test_the_settings_that_differ_are_highlighted_and_the_best_run_per_dof_marked(runs, comparison):
    _, page = comparison
    differ = _table_after(page, "Settings that differ")
    assert "<code>renders_per_frame</code></td><td class=\"differs\">60</td><td class=\"differs\">120</td>" in differ
    assert "<code>optimizer</code>" not in differ  # the same in both: in the shared list
    per_dof = _table_after(page, "Error per DOF")
    rows = re.findall(r"<tr><td><code>([^<]+)</code> \((deg|mm)\)</td>(.*?)</tr>", per_dof)
    assert rows and "index_flex1" in [name for name, _, _ in rows]
    for name, unit, cells in rows:
        values = [float(v) for v in re.findall(r"<td[^>]*>([\d.]+)", cells)]
        best = [float(v) for v in re.findall(r'<td class="best"[^>]*>([\d.]+)', cells)]
        assert len(values) == 2 and best and all(b == min(values) for b in best), (name, cells)
        expected = [RunSeries.read(r).columns[f"err_{unit}_{name}"].mean() for r in runs]
        assert values == pytest.approx(expected, abs=0.006)


def test_runs_of_a_sweep_compare_without_videos_and_their_pages_say_why_they_have_none(tmp_path):
    sweep = {"name": "pair", "base": {"frames": 3, "resolution": "40x30", "cameras": 1},
             "grid": {"optimizer": ["hierarchical-greedy", "random-search"]}}
    run_sweep(sweep_from_dict(sweep), tmp_path / "sweep", workers=1, progress=False)
    folders = sorted(p.parent for p in (tmp_path / "sweep" / "runs").glob("*/summary.json"))
    assert len(folders) == 2
    own = (folders[0] / "report.html").read_text()
    assert "sweep runs write no video" in own and "<code>silenv track --config summary.json" in own
    assert "--no-video" not in own
    page = compare_runs(folders, tmp_path / "cmp").read_text()
    assert page.count("No video:") == 1 and "none of these 2 runs has a readable video.mp4" in page
    assert 'id="play-all"' not in page and "<video" not in page
    assert '<td class="differs">hierarchical-greedy</td><td class="differs">random-search</td>' in page \
        or '<td class="differs">random-search</td><td class="differs">hierarchical-greedy</td>' in page


@pytest.fixture(scope="module")
def odd_runs(tmp_path_factory):
    """Runs that cannot be compared with ``runs``: another sequence, fewer frames (no videos)."""
    root = tmp_path_factory.mktemp("odd")
    other = _track(root / "abduction", "--budget", "60", "--sequence", "abduction", "--no-video")
    short = root / "short"
    assert main(["track", "--frames", "6", "--budget", "60", "--quiet", "--no-video", "--out", str(short)]) == 0
    return other, short


def _refused(capsys, *argv):
    with pytest.raises(SystemExit) as exit_:
        main(["report", *map(str, argv)])
    assert exit_.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("silenv report: error: "), err
    return err


def test_what_cannot_be_compared_is_refused_in_one_line(runs, odd_runs, tmp_path, capsys):
    out = tmp_path / "out"
    assert "at least 2 run folders" in _refused(capsys, runs[0], "--out", out)
    assert "given twice" in _refused(capsys, runs[0], runs[0], "--out", out)
    empty = tmp_path / "empty"
    empty.mkdir()
    assert f"{empty} has no summary.json" in _refused(capsys, runs[0], empty, "--out", out)
    (empty / "summary.json").write_text("{}")
    assert f"{empty} has no metrics.csv" in _refused(capsys, runs[0], empty, "--out", out)
    assert "is not a folder" in _refused(capsys, runs[0], tmp_path / "missing", "--out", out)
    message = _refused(capsys, runs[0], odd_runs[0], "--out", out)
    assert "different sequences" in message and "hand / flexion" in message and "hand / abduction" in message
    message = _refused(capsys, runs[0], odd_runs[1], "--out", out)
    assert "different frame counts" in message and "10 frames" in message and "6 frames" in message
    assert not out.exists()  # nothing written before every check passed


def test_an_out_that_cannot_be_written_or_holds_a_run_is_refused(runs, tmp_path, capsys):
    a_file = tmp_path / "file"
    a_file.write_text("x")
    assert "which is a file" in _refused(capsys, runs[0], runs[1], "--out", a_file / "cmp")
    assert "holds a run" in _refused(capsys, runs[0], runs[1], "--out", runs[1])
    assert (runs[1] / "report.html").read_text().startswith("<!DOCTYPE html>")
    assert "silenv run:" in (runs[1] / "report.html").read_text()  # its own page, untouched


def test_runs_of_different_random_motions_are_refused_by_their_truth(tmp_path, capsys):
    flags = ["--sequence", "random", "--budget", "60", "--frames", "4", "--no-video", "--resolution", "40x30"]
    for seed in (0, 1):
        assert main(["track", "--quiet", "--seed", str(seed), "--out", str(tmp_path / f"seed{seed}"), *flags]) == 0
    message = _refused(capsys, tmp_path / "seed0", tmp_path / "seed1", "--out", tmp_path / "cmp")
    assert "the runs track different motions: the true " in message and "seeds 0 and 1" in message


@pytest.fixture(scope="module")
def sweep_report(tmp_path_factory):
    """A sweep of two methods on a scripted motion (its seeds alike) and a random one (its seeds differ)."""
    folder = tmp_path_factory.mktemp("overlays") / "sweep"
    sweep = {"name": "overlays", "base": {"frames": 3, "resolution": "40x30", "cameras": 1,
                                          "renders_per_frame": 60},
             "grid": {"optimizer": ["hierarchical-greedy", "random-search"], "sequence": ["flexion", "random"]},
             "seeds": [0, 1]}
    assert main(["compare", _sweep_file(tmp_path_factory, sweep), "--out", str(folder), "--workers", "1",
                 "--quiet"]) == 0
    return folder


def _sweep_file(tmp_path_factory, sweep):
    path = tmp_path_factory.mktemp("sweep-file") / "sweep.json"
    path.write_text(json.dumps(sweep))
    return str(path)


def test_a_sweep_report_overlays_a_rows_seeds_where_they_track_one_motion(sweep_report):
    md = (sweep_report / "report.md").read_text()
    rows = [line for line in md.splitlines() if line.startswith("| hand /")]
    assert len(rows) == 4
    flexion = [r for r in rows if r.startswith("| hand / flexion")]
    random_ = [r for r in rows if r.startswith("| hand / random")]
    assert all(re.search(r"\[overlay\]\(overlays/row-\d\.html\)", r) for r in flexion)
    assert not any("[overlay]" in r for r in random_)
    assert "2 of the 4 rows are not overlaid: their seeds track different motions" in md
    page = (sweep_report / re.search(r"\[overlay\]\((overlays/row-\d\.html)\)", flexion[0]).group(1)).read_text()
    data = _data(page)
    names = [t["name"] for t in next(c for c in data["charts"] if c["id"] == "chart-error")["traces"]]
    assert len(names) == 2 and all("flexion" in n for n in names) and {"seed0", "seed1"} == {
        re.search(r"seed\d", n).group(0) for n in names}
    assert '<script src="plotly.min.js"></script>' in page and get_plotlyjs()[:2000] not in page
    assert (sweep_report / "overlays" / "plotly.min.js").read_text() == get_plotlyjs()
    assert "silenv&#x27;s sweep report" in page


def test_a_sweep_report_puts_the_methods_side_by_side_per_motion_and_seed(sweep_report):
    md = (sweep_report / "report.md").read_text()
    side = md[md.index("## Methods side by side"):]
    listed = re.findall(r"^- (hand / \w+), (.+?): (.+)$", side, re.M)
    assert [(m, s) for m, s, _ in listed] == [("hand / flexion", "all runs"), ("hand / random", "all runs")]
    for motion, _, links in listed:
        pages = re.findall(r"\[seed (\d)\]\((overlays/methods-\d\.html)\)", links)
        assert [seed for seed, _ in pages] == ["0", "1"]
        for seed, address in pages:
            data = _data((sweep_report / address).read_text())
            traces = next(c for c in data["charts"] if c["id"] == "chart-error")["traces"]
            assert sorted(t["name"].split("-")[0] for t in traces) == ["hierarchical", "random"]
            assert all(f"seed{seed}" in t["name"] and motion.split(" / ")[1] in t["name"] for t in traces)
    html = (sweep_report / "report.html").read_text()
    assert "<h2>Methods side by side</h2>" in html and 'href="overlays/methods-1.html"' in html


def test_a_sweep_report_caps_its_overlay_pages_says_so_and_clears_an_earlier_reports(sweep_report, tmp_path,
                                                                                     monkeypatch):
    import silenv.experiments.sweep_overlays as overlays
    from silenv.experiments.sweep_report import plot_sweep

    out = tmp_path / "report"
    plot_sweep(sweep_report / "results.csv", out)
    pages = sorted(p.name for p in (out / "overlays").glob("*.html"))
    assert pages == ["methods-1.html", "methods-2.html", "methods-3.html", "methods-4.html", "row-1.html",
                     "row-2.html"]
    monkeypatch.setattr(overlays, "MAX_PAGES", 3)
    notes = plot_sweep(sweep_report / "results.csv", out).notes
    assert "methods side by side pages: 3 not written, past the report's 3 overlay pages" in notes
    assert len(list((out / "overlays").glob("*.html"))) == 3  # the earlier report's other pages are gone
    monkeypatch.setattr(overlays, "MAX_RUNS", 1)
    notes = plot_sweep(sweep_report / "results.csv", out).notes
    assert "overlays of a row's seeds: 4 not written, each of more than 1 runs (one colour per run)" in notes
    assert not (out / "overlays").exists()  # nothing written: no folder, no plotly.js
