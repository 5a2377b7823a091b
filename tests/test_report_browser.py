"""report.html and the comparison page (silenv report) opened in a real browser (headless Chromium through
selenium): they load without console errors, plotly draws every chart, the video plays, the frame slider,
a click on a chart and a worst-frame link seek the video(s) and move the charts' cursor, and the page
fetches nothing but its own files. Skipped where no browser is installed, except under CI
(SILENV_REQUIRE_BROWSER=1, set by .ci/run), where a missing browser fails."""

import json
import os

import pytest
from selenium.common.exceptions import TimeoutException
from selenium.webdriver.support.ui import WebDriverWait

from silenv.cli import main
from silenv.core.exceptions import RendererError
from silenv.output.browser import VIDEO_PLAYS, find_chromium, headless_chromium, open_page

FRAMES, FPS = 10, 25.0

# the charts plotly drew: their number, those with an SVG, and the traces drawn
CHARTS_DRAWN = """
const data = JSON.parse(document.getElementById("chart-data").textContent);
const plots = Array.from(document.querySelectorAll(".js-plotly-plot"));
return {expected: data.charts.length, plots: plots.length,
        withSvg: plots.filter(p => p.querySelector(".main-svg")).length,
        traces: plots.map(p => p.querySelectorAll(".scatterlayer .trace").length)};
"""

# an async script: once every video has its metadata, runs arguments[0] (a function's body, which moves
# to another frame), waits until every video has seeked, and reports the videos' times, the slider, the
# frame label and each chart's cursor
AFTER_SEEK = """
const done = arguments[arguments.length - 1];
const move = new Function(arguments[0]);
const videos = Array.from(document.querySelectorAll("video"));
const report = () => setTimeout(() => done({
    times: videos.map(v => v.currentTime), slider: document.getElementById("frame-slider").value,
    label: document.getElementById("frame-label").textContent,
    cursors: Array.from(document.querySelectorAll(".js-plotly-plot")).map(d => d.layout.shapes[0].x0)}), 100);
Promise.all(videos.map(v => v.readyState >= 1 ? Promise.resolve() :
                       new Promise(r => v.addEventListener("loadedmetadata", r, {once: true})))).then(() => {
  const seeked = videos.map(v => new Promise(r => v.addEventListener("seeked", r, {once: true})));
  move();
  Promise.all(seeked).then(report);
  if (!videos.length) report();
});
"""

SLIDE_TO = """const s = document.getElementById("frame-slider"); s.value = "%d";
s.dispatchEvent(new Event("input"));"""

# every resource the page loaded (the page itself, its video), by URL
RESOURCES = """return [performance.getEntriesByType("navigation").map(e => e.name),
                       performance.getEntriesByType("resource").map(e => e.name)].flat();"""


@pytest.fixture(scope="module")
def browser():
    found = find_chromium()
    if isinstance(found, str):
        if os.environ.get("SILENV_REQUIRE_BROWSER") == "1":
            pytest.fail(f"the browser test must run here (SILENV_REQUIRE_BROWSER=1), but {found}")
        pytest.skip(f"no browser to open report.html in: {found}")
    with headless_chromium() as driver:
        yield driver


@pytest.fixture(scope="module")
def run_folder(tmp_path_factory):
    out = tmp_path_factory.mktemp("browser") / "run"
    assert main(["track", "--frames", str(FRAMES), "--fps", str(FPS), "--budget", "60", "--quiet",
                 "--out", str(out)]) == 0
    return out


@pytest.fixture(scope="module")
def comparison(run_folder, tmp_path_factory):
    root = tmp_path_factory.mktemp("browser-compare")
    other = root / "budget-120"
    assert main(["track", "--frames", str(FRAMES), "--fps", str(FPS), "--budget", "120", "--quiet",
                 "--out", str(other)]) == 0
    assert main(["report", str(run_folder), str(other), "--out", str(root / "report")]) == 0
    return root / "report" / "report.html"


def _no_console_errors(browser):
    errors = [e for e in browser.get_log("browser") if e["level"] == "SEVERE"]
    assert errors == [], errors


def _only_local_files(browser):
    loaded = browser.execute_script(RESOURCES)
    assert loaded and all(url.startswith("file:") for url in loaded), loaded


def _charts_drawn(browser):
    """What plotly drew, once it has drawn every chart (a loaded machine may take seconds after the load
    event; waited for up to a minute, then reported with the console's messages)."""
    try:
        WebDriverWait(browser, 60, poll_frequency=0.2).until(
            lambda b: (lambda d: d["plots"] == d["withSvg"] == d["expected"])(b.execute_script(CHARTS_DRAWN)))
    except TimeoutException:
        pytest.fail(f"plotly drew {browser.execute_script(CHARTS_DRAWN)} within a minute; console: "
                    f"{browser.get_log('browser')}")
    drawn = browser.execute_script(CHARTS_DRAWN)
    assert drawn["expected"] >= 3 and drawn["plots"] == drawn["withSvg"] == drawn["expected"], drawn
    assert all(n >= 1 for n in drawn["traces"]), drawn
    return drawn


def test_the_report_loads_shows_its_picture_and_plays_its_video(browser, run_folder):
    open_page(browser, run_folder / "report.html")
    assert "silenv run: hand / flexion" in browser.title
    images = browser.execute_script(
        "return Array.from(document.images).map(i => [i.alt, i.complete, i.naturalWidth, i.naturalHeight])")
    assert len(images) == 1 and all(ok and w > 100 and h > 100 for _, ok, w, h in images), images
    played = browser.execute_async_script(VIDEO_PLAYS)
    assert "error" not in played, played
    assert played["duration"] == pytest.approx(FRAMES / FPS, abs=0.05)
    assert played["presentedFrames"] >= 1 and played["readyState"] >= 2 and played["width"] > 0
    _no_console_errors(browser)
    summary = json.loads((run_folder / "summary.json").read_text())
    assert f"{summary['mean_iou']:.3f}" in browser.find_element("tag name", "body").text


def test_the_charts_render_and_the_slider_clicks_and_links_seek_the_video(browser, run_folder):
    open_page(browser, run_folder / "report.html")
    drawn = _charts_drawn(browser)
    assert drawn["traces"][1] == 3  # IoU: all cameras, front, side
    browser.execute_script("document.querySelector('video').pause()")
    moved = browser.execute_async_script(AFTER_SEEK, SLIDE_TO % 7)
    assert moved["times"] == [pytest.approx(7.5 / FPS, abs=1e-3)]
    assert moved["slider"] == "7" and moved["label"].startswith("frame 7")
    assert moved["cursors"] == [7] * drawn["plots"]  # the cursor on every chart
    clicked = browser.execute_async_script(
        AFTER_SEEK, 'document.getElementById("chart-error").emit("plotly_click", {points: [{x: 3}]});')
    assert clicked["times"] == [pytest.approx(3.5 / FPS, abs=1e-3)] and clicked["cursors"][0] == 3
    link = browser.execute_script("return Number(document.querySelector('#worst-frames a').dataset.index)")
    linked = browser.execute_async_script(AFTER_SEEK, "document.querySelector('#worst-frames a').click();")
    assert linked["times"] == [pytest.approx((link + 0.5) / FPS, abs=1e-3)] and linked["slider"] == str(link)
    played = browser.execute_async_script(VIDEO_PLAYS)  # the cursor follows the playing video
    assert "error" not in played, played
    following = browser.execute_async_script(
        "const done = arguments[arguments.length - 1]; const v = document.querySelector('video'); v.pause();"
        "setTimeout(() => done([Math.floor(v.currentTime * 25),"
        " Number(document.getElementById('frame-slider').value)]), 300);")
    assert abs(following[0] - following[1]) <= 1, following
    _no_console_errors(browser)
    _only_local_files(browser)


def test_the_comparison_page_renders_and_one_slider_seeks_both_videos(browser, comparison):
    open_page(browser, comparison)
    assert "silenv comparison: hand / flexion, 2 runs" in browser.title
    drawn = _charts_drawn(browser)
    assert drawn["traces"][0] == 2  # pixel error: one trace per run
    moved = browser.execute_async_script(AFTER_SEEK, SLIDE_TO % 4)
    assert moved["times"] == [pytest.approx(4.5 / FPS, abs=1e-3)] * 2
    assert moved["cursors"] == [4] * drawn["plots"]
    played = browser.execute_async_script(VIDEO_PLAYS)
    assert "error" not in played and played["presentedFrames"] >= 1, played
    _no_console_errors(browser)
    _only_local_files(browser)


@pytest.fixture(scope="module")
def sweep_overlay(tmp_path_factory):
    """A sweep's methods-side-by-side page, which loads plotly.js from beside it."""
    folder = tmp_path_factory.mktemp("browser-sweep") / "sweep"
    sweep = {"name": "pair", "base": {"frames": 4, "resolution": "40x30", "cameras": 1, "renders_per_frame": 60},
             "grid": {"optimizer": ["hierarchical-greedy", "random-search"]}}
    path = folder.parent / "sweep.json"
    path.write_text(json.dumps(sweep))
    assert main(["compare", str(path), "--out", str(folder), "--workers", "1", "--quiet"]) == 0
    return folder / "overlays" / "methods-1.html"


def test_a_sweep_overlay_draws_its_charts_with_the_shared_plotly_and_fetches_only_local_files(browser,
                                                                                            sweep_overlay):
    open_page(browser, sweep_overlay)
    assert "silenv comparison: hand / flexion, 2 runs" in browser.title
    drawn = _charts_drawn(browser)
    assert drawn["traces"][0] == 2
    moved = browser.execute_async_script(AFTER_SEEK, SLIDE_TO % 2)
    assert moved["cursors"] == [2] * drawn["plots"] and moved["label"] == "frame 2"
    _no_console_errors(browser)
    _only_local_files(browser)
    assert browser.execute_script('return document.querySelector("script[src]").src').endswith(
        "/overlays/plotly.min.js")  # the charts were drawn by the shared copy: the page inlines none


class _StillLoading:
    """A driver whose page never finishes loading."""

    def get(self, url):
        self.url = url

    def execute_script(self, script):
        return "loading"


def test_a_page_that_does_not_finish_loading_is_named_with_its_state(tmp_path):
    page = tmp_path / "report.html"
    driver = _StillLoading()
    with pytest.raises(RendererError, match=r"report\.html had not loaded 0\.3 s after .*'loading'"):
        open_page(driver, page, timeout=0.3)
    assert driver.url == page.resolve().as_uri()
