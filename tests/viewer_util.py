"""Helpers for the tests that open the logs and the report in real viewers: Chromium's flags and
where it is, and whether the video can be drawn here."""

from __future__ import annotations

import shutil

import pytest

#: Chromium's flags: headless with software WebGL (SwiftShader), nothing fetched in the background.
CHROMIUM_FLAGS = ("--headless=new", "--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
                  "--disable-gpu-sandbox", "--disable-background-networking", "--disable-component-update",
                  "--disable-sync", "--no-first-run", "--disable-dev-shm-usage", "--window-size=1280,800")


def video_works() -> bool:
    from gsmpc.logs.video import FrameRenderer, VideoError

    try:
        FrameRenderer(0.5, (64, 64)).close()
        return True
    except VideoError:
        return False


def chromium() -> tuple[str, str]:
    browser = shutil.which("chromium") or shutil.which("chromium-browser") or shutil.which("google-chrome")
    driver = shutil.which("chromedriver")
    if browser is None or driver is None:
        pytest.skip("Chromium and its driver are not installed (Debian: apt-get install chromium chromium-driver)")
    return browser, driver
