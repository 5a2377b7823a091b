"""report.html opened in a real browser (headless Chromium through selenium): it loads without console
errors, every image loads, and the video plays. Skipped where no browser is installed, except under CI
(SILENV_REQUIRE_BROWSER=1, set by .ci/run), where a missing browser fails."""

import json
import os

import pytest

from silenv.cli import main
from silenv.output.browser import VIDEO_PLAYS, file_url, find_chromium, headless_chromium

FRAMES, FPS = 10, 25.0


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


def test_the_report_loads_shows_its_images_and_plays_its_video(browser, run_folder):
    browser.get(file_url(run_folder / "report.html"))
    assert browser.execute_script("return document.readyState") == "complete"
    assert "silenv run: hand / flexion" in browser.title
    images = browser.execute_script(
        "return Array.from(document.images).map(i => [i.alt, i.complete, i.naturalWidth, i.naturalHeight])")
    assert len(images) == 3 and all(ok and w > 100 and h > 100 for _, ok, w, h in images), images
    played = browser.execute_async_script(VIDEO_PLAYS)
    assert "error" not in played, played
    assert played["duration"] == pytest.approx(FRAMES / FPS, abs=0.05)
    assert played["presentedFrames"] >= 1 and played["readyState"] >= 2 and played["width"] > 0
    errors = [e for e in browser.get_log("browser") if e["level"] == "SEVERE"]
    assert errors == [], errors
    summary = json.loads((run_folder / "summary.json").read_text())
    assert f"{summary['mean_iou']:.3f}" in browser.find_element("tag name", "body").text
