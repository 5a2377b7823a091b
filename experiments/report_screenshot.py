"""The README's pictures of the run page and the comparison page: ``python experiments/report_screenshot.py``.

Tracks the main job (``make demo``'s settings) into ``runs/report-screenshot`` and the same sequence with
PSO at 1,600 renders per frame into ``runs/report-screenshot-pso`` (``--run`` and ``--other`` name run
folders already written instead), overlays the two with ``silenv report`` into
``runs/report-screenshot-compare``, opens the pages in headless Chromium (``silenv.output.browser``),
moves the frame slider to ``--frame`` and writes, into ``experiments/figures/`` (``--figures``):

- ``report.png``: the top of the run page (summary cards, per-camera IoU among them);
- ``report_video.png``: its frame-by-frame section: the slider, the video at that frame, the worst frames;
- ``report_charts.png``: its charts, the cursor on that frame;
- ``report_compare.png``: the comparison page's videos side by side and its charts, at that frame.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

from silenv.cli import main as silenv_main
from silenv.output.browser import headless_chromium, open_page
from silenv.output.files import atomic_path

# an async script: once the videos have their first picture, hides the players' buttons (the picture, not
# the controls), moves the slider to arguments[0] and waits for every video to show that frame
_SEEK = """
const done = arguments[arguments.length - 1];
const index = arguments[0];
const videos = Array.from(document.querySelectorAll("video"));
Promise.all(videos.map(v => v.readyState >= 2 ? Promise.resolve() :
                       new Promise(r => v.addEventListener("loadeddata", r, {once: true})))).then(() => {
  for (const v of videos) { v.pause(); v.controls = false; }
  const seeked = videos.map(v => new Promise(r => v.addEventListener("seeked", r, {once: true})));
  const slider = document.getElementById("frame-slider");
  slider.value = String(index);
  slider.dispatchEvent(new Event("input"));
  Promise.all(seeked).then(() => setTimeout(() => done(videos.map(v => v.currentTime)), 300));
});
"""
# scrolls arguments[0] to the top of the window, under the sticky slider
_SCROLL = """
const top = arguments[0].getBoundingClientRect().top + window.scrollY;
window.scrollTo(0, top - document.querySelector(".frame-bar").offsetHeight - 8);
"""


def _write(path: Path, png: bytes) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as temp:
        temp.write_bytes(png)
    print(f"wrote {path}")


def _track(out: Path, *flags: str) -> None:
    status = silenv_main(["track", "--out", str(out), "--overwrite", "--quiet", *flags])
    if status:
        raise SystemExit(status)


def _shoot(browser: Any, heading: str, path: Path) -> None:
    """A screenshot of the window with the ``<h2>`` titled ``heading`` at its top."""
    browser.execute_script(_SCROLL, browser.find_element("xpath", f"//h2[text()='{heading}']"))
    time.sleep(0.3)  # the scroll drawn
    _write(path, browser.get_screenshot_as_png())


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--run", type=Path, help="a run folder with report.html (default: track the main job)")
    parser.add_argument("--other", type=Path,
                        help="a second run of the same sequence to compare with (default: track it with PSO)")
    parser.add_argument("--figures", type=Path, default=Path(__file__).parent / "figures",
                        help="folder of the screenshots (default: experiments/figures)")
    parser.add_argument("--frame", type=int, default=40, help="index of the frame shown (default: 40)")
    args = parser.parse_args()
    run, other = args.run, args.other
    if run is None:
        run = Path("runs/report-screenshot")
        _track(run)
    if other is None:
        other = Path("runs/report-screenshot-pso")
        _track(other, "--optimizer", "pso", "--budget", "1600")
    compare = Path("runs/report-screenshot-compare")
    status = silenv_main(["report", str(run), str(other), "--out", str(compare)])
    if status:
        return status
    with headless_chromium(width=1200, height=1300) as browser:
        open_page(browser, run / "report.html")
        _write(args.figures / "report.png", browser.get_screenshot_as_png())
        browser.execute_async_script(_SEEK, args.frame)
        _shoot(browser, "Frame by frame", args.figures / "report_video.png")
        _shoot(browser, "Error over time", args.figures / "report_charts.png")
        open_page(browser, compare / "report.html")
        browser.execute_async_script(_SEEK, args.frame)
        _shoot(browser, "Videos", args.figures / "report_compare.png")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
