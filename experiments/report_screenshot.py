"""The README's pictures of a run report: ``python experiments/report_screenshot.py [--run DIR]``.

Tracks the main job (``make demo``'s settings) into ``runs/report-screenshot`` unless ``--run`` names a
run folder already written, opens its ``report.html`` in headless Chromium (``silenv.output.browser``) and
writes two screenshots: the top of the page (``report.png``) and the video paused on a frame
(``report_video.png``), into ``experiments/figures/`` (``--figures`` changes it).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from silenv.cli import main as silenv_main
from silenv.output.browser import VIDEO_PLAYS, file_url, headless_chromium
from silenv.output.files import atomic_path

_SEEK = """
const done = arguments[arguments.length - 1];
const video = document.querySelector("video");
video.pause();
video.controls = false;  // the picture, not the player's buttons
video.addEventListener("seeked", () => done(video.currentTime), {once: true});
video.currentTime = arguments[0];
"""


def _write(path: Path, png: bytes) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as temp:
        temp.write_bytes(png)
    print(f"wrote {path}")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--run", type=Path, help="a run folder with report.html (default: track the main job)")
    parser.add_argument("--figures", type=Path, default=Path(__file__).parent / "figures",
                        help="folder of the screenshots (default: experiments/figures)")
    parser.add_argument("--seconds", type=float, default=1.6, help="video time of the frame shown (default: 1.6)")
    args = parser.parse_args()
    run = args.run
    if run is None:
        run = Path("runs/report-screenshot")
        status = silenv_main(["track", "--out", str(run), "--overwrite", "--quiet"])
        if status:
            return status
    page = run / "report.html"
    if not page.is_file():
        parser.error(f"{page} does not exist: give --run a run folder written by silenv track")
    with headless_chromium(width=1100, height=1300) as browser:
        browser.get(file_url(page))
        _write(args.figures / "report.png", browser.get_screenshot_as_png())
        played = browser.execute_async_script(VIDEO_PLAYS)
        if "error" in played:
            raise SystemExit(f"the report's video does not play: {played['error']}")
        browser.execute_async_script(_SEEK, args.seconds)
        figure = browser.find_element("css selector", "video").find_element("xpath", "..")
        browser.execute_script("arguments[0].scrollIntoView()", figure)
        _write(args.figures / "report_video.png", figure.screenshot_as_png)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
