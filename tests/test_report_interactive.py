"""The interactive run page (report.html) as HTML: plotly inlined once and nothing fetched, the charts'
data as metrics.csv holds it (per-camera IoU included), the worst frames in order, the frame slider tied
to the video's frame rate, and a reason for a missing video that is true."""

import csv
import json
import re

import numpy as np
import pytest
from plotly.offline import get_plotlyjs

from silenv.output.report import moving_dofs, write_report
from silenv.tracking.build import build

FRAMES = 8


@pytest.fixture(scope="module")
def run_page(tmp_path_factory):
    """A short ground-truth run with 2 cameras, written with its video; its page, metrics and result."""
    run = build(frames=FRAMES, renders_per_frame=60)
    result = run.track()
    written = write_report(result, run.model, tmp_path_factory.mktemp("run"))
    with written["metrics"].open() as fh:
        rows = list(csv.DictReader(fh))
    return written["report"].read_text(), rows, result


def chart_data(page: str) -> dict:
    found = re.search(r'<script id="chart-data" type="application/json">(.*?)</script>', page, re.S)
    assert found, "no chart data on the page"
    return json.loads(found.group(1))  # "<\/" is JSON's escape of "</"


def without_scripts(page: str) -> str:
    return re.sub(r"<script\b[^>]*>.*?</script>", "", page, flags=re.S)


def test_plotly_is_inlined_once_and_the_page_loads_nothing_from_a_network(run_page):
    page, _, _ = run_page
    assert re.findall(r"<script\b[^>]*\bsrc=", page) == []  # every script is inline
    assert page.count(get_plotlyjs()[:2000]) == 1
    markup = without_scripts(page)
    assert not re.search(r"(src|href)=\"(https?:)?//", markup)
    assert "cdn" not in markup.lower()


def test_the_charts_hold_one_point_per_frame_as_metrics_csv_holds_it(run_page):
    page, rows, result = run_page
    data = chart_data(page)
    assert data["frames"] == list(range(FRAMES)) and data["fps"] == 25.0
    charts = {c["id"]: c for c in data["charts"]}
    assert {"chart-error", "chart-iou", "chart-joints"} <= set(charts)
    for chart in data["charts"]:
        for trace in chart["traces"]:
            assert trace["x"] == data["frames"] and len(trace["y"]) == FRAMES, (chart["id"], trace["name"])
        assert chart["layout"]["shapes"][0]["x0"] == 0  # the cursor, at the first frame
    error = charts["chart-error"]["traces"][0]["y"]
    assert error == pytest.approx([float(r["pixel_error"]) for r in rows])
    names = result.scene.pose_space.names
    moving = [names[i] for i in moving_dofs(result)[0]]
    dof_titles = [c["layout"]["title"]["text"].split(" [")[0] for c in data["charts"]
                  if c["id"].startswith("chart-dof")]
    assert dof_titles == moving
    flex = next(c for c in data["charts"] if c["layout"]["title"]["text"] == "index_flex1 [deg]")
    by_name = {t["name"]: t["y"] for t in flex["traces"]}
    assert by_name["true"] == pytest.approx(np.degrees(result.truths[:, names.index("index_flex1")]), abs=1e-3)
    assert by_name["tracked"] == pytest.approx([float(r["pose_deg_index_flex1"]) for r in rows])


def test_the_iou_chart_and_the_cards_show_each_camera(run_page):
    page, rows, result = run_page
    iou = next(c for c in chart_data(page)["charts"] if c["id"] == "chart-iou")
    traces = {t["name"]: t for t in iou["traces"]}
    cameras = result.settings["cameras"]
    assert cameras == ["front", "side"]
    assert set(traces) == {"IoU, all cameras", "IoU front", "IoU side"}
    for camera in cameras:
        assert traces[f"IoU {camera}"]["y"] == pytest.approx([float(r[f"iou_{camera}"]) for r in rows])
        assert traces[f"IoU {camera}"]["visible"] is True
        mean = result.summary()[f"mean_iou_{camera}"]
        assert f"mean IoU, camera {camera}" in page and f"{mean:.3f}" in page


def test_the_worst_frames_are_listed_lowest_iou_first_each_a_link_to_its_moment(run_page):
    page, rows, result = run_page
    listed = re.search(r'<ol class="worst" id="worst-frames">(.*?)</ol>', page, re.S).group(1)
    indices = [int(i) for i in re.findall(r'data-index="(\d+)"', listed)]
    ious = np.array([float(r["iou"]) for r in rows])
    assert indices == list(np.argsort(ious, kind="stable")[:5])
    assert ious[indices].tolist() == sorted(ious[indices].tolist())
    assert result.records[indices[0]].frame == int(np.argmin(result.ious))  # the frame pictured below
    assert f"frame {indices[0]}</a> ({indices[0] / 25:.2f} s): IoU {ious[indices[0]]:.3f}" in listed


def test_the_slider_spans_the_frames_and_the_video_carries_its_frame_rate(run_page):
    page, _, _ = run_page
    slider = re.search(r'<input id="frame-slider"[^>]*>', page).group(0)
    assert 'min="0"' in slider and f'max="{FRAMES - 1}"' in slider
    assert re.search(r'<video id="video" data-fps="25" [^>]*src="video.mp4"', page)


def test_a_page_without_plots_carries_no_plotly_and_says_why_the_video_is_missing(tmp_path):
    run = build(frames=3, renders_per_frame=60)
    result = run.track()
    page = write_report(result, run.model, tmp_path / "a", video=False, plot=False)["report"].read_text()
    assert get_plotlyjs()[:2000] not in page and len(page) < 300_000
    assert "No video: it was turned off (--no-video)" in page
    assert 'id="worst-frames"' in page and chart_data(page)["charts"] == []
    reason = "sweep runs write no video; repeat it with `silenv track --config summary.json --out DIR`"
    page = write_report(result, run.model, tmp_path / "b", video=False, no_video_reason=reason)["report"].read_text()
    assert ("No video: sweep runs write no video; repeat it with <code>silenv track --config summary.json --out "
            "DIR</code>") in page
    assert "--no-video" not in without_scripts(page)


def test_the_charts_and_video_are_tied_by_the_player_script(run_page):
    page, _, _ = run_page
    player = page[page.rindex("<script>"):]
    for needle in ("plotly_click", "timeupdate", 'getElementById("frame-slider")', "a[data-index]",
                   "(index + 0.5) / Number(v.dataset.fps)", '"shapes[0].x0"'):
        assert needle in player, needle


def test_the_interactive_page_is_one_file_of_a_reasonable_size(run_page):
    page, _, _ = run_page
    assert len(page.encode()) < len(get_plotlyjs().encode()) + 400_000
