"""Look at a report page as a person would: a headless Chromium driven through selenium.

For the suite's browser test and the README's screenshot (``experiments/report_screenshot.py``), not for
tracking. It uses the system's browser and driver (Debian: ``apt-get install chromium chromium-driver``)
and never downloads one: selenium's own browser download is skipped by naming both.
"""

from __future__ import annotations

import os
import shutil
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from silenv.core.exceptions import RendererError

__all__ = ["find_chromium", "headless_chromium", "file_url", "open_page", "VIDEO_PLAYS"]

_BROWSERS = ("chromium", "chromium-browser", "google-chrome", "chrome")
_DRIVERS = ("chromedriver",)


def find_chromium() -> tuple[str, str] | str:
    """``(browser, driver)`` paths, or a sentence saying what is missing (``SILENV_CHROMIUM`` and
    ``SILENV_CHROMEDRIVER`` name them where they are not on PATH)."""
    browser = os.environ.get("SILENV_CHROMIUM") or next(filter(None, map(shutil.which, _BROWSERS)), None)
    driver = os.environ.get("SILENV_CHROMEDRIVER") or next(filter(None, map(shutil.which, _DRIVERS)), None)
    try:
        import selenium  # noqa: F401
    except ImportError:
        return "selenium is not installed (pip install 'silenv[dev]')"
    if browser is None or driver is None:
        missing = " and ".join(n for n, p in (("chromium", browser), ("chromedriver", driver)) if p is None)
        return f"no {missing} on PATH (Debian: apt-get install chromium chromium-driver)"
    return browser, driver


@contextmanager
def headless_chromium(width: int = 1200, height: int = 1400) -> Iterator[Any]:
    """A selenium WebDriver of a headless Chromium whose console messages ``get_log("browser")`` returns."""
    found = find_chromium()
    if isinstance(found, str):
        raise RendererError(f"cannot open a browser: {found}")
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    options = webdriver.ChromeOptions()
    options.binary_location = found[0]
    for arg in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage", "--hide-scrollbars",
                "--mute-audio", "--autoplay-policy=no-user-gesture-required", f"--window-size={width},{height}",
                "--allow-file-access-from-files"):
        options.add_argument(arg)
    options.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    driver = webdriver.Chrome(service=Service(found[1]), options=options)
    try:
        driver.set_script_timeout(20)
        yield driver
    finally:
        driver.quit()


def file_url(path: str | Path) -> str:
    return Path(path).resolve().as_uri()


def open_page(driver: Any, path: str | Path, timeout: float = 60.0) -> None:
    """Open a local page and return once its document has loaded (``document.readyState`` is complete).

    ChromeDriver's ``get`` may return while a large page is still loading, as it did once in CI on a busy
    machine; this waits up to ``timeout`` seconds more and raises ``RendererError`` naming the page's state.
    """
    from selenium.common.exceptions import TimeoutException
    from selenium.webdriver.support.ui import WebDriverWait

    driver.get(file_url(path))
    try:
        WebDriverWait(driver, timeout, poll_frequency=0.1).until(
            lambda d: d.execute_script("return document.readyState") == "complete")
    except TimeoutException:
        state = driver.execute_script("return document.readyState")
        raise RendererError(f"{path} had not loaded {timeout:g} s after it was opened "
                            f"(document.readyState is {state!r})") from None


# an async script: plays the page's video and reports once a frame has been shown (or the error)
VIDEO_PLAYS = """
const done = arguments[arguments.length - 1];
const video = document.querySelector("video");
if (!video) { done({error: "no video element"}); return; }
const report = (extra) => done(Object.assign({duration: video.duration, readyState: video.readyState,
    width: video.videoWidth, height: video.videoHeight, time: video.currentTime}, extra));
const failed = () => report({error: "media error " + (video.error && video.error.code)});
if (video.error || video.networkState === 3) { failed(); return; }  // failed before this script ran
video.addEventListener("error", failed);
const play = () => video.play().then(() => {
    video.requestVideoFrameCallback((now, meta) => report({presentedFrames: meta.presentedFrames}));
}).catch((e) => report({error: String(e)}));
if (video.readyState >= 2) play(); else video.addEventListener("loadeddata", play, {once: true});
"""
