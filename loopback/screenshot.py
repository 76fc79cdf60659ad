"""A screenshot of the live view's page, taken mid-flight, for the run directory and the report.

The page is loaded in headless Chromium through Selenium's chromedriver, the
same way tests/test_view.py drives it; the picture is taken once every
drone's marker is on the page. Chromium and chromedriver come from the
system (Debian's ``chromium`` and ``chromium-driver``): nothing is
downloaded. Where either or Selenium is missing, :func:`capture` raises
:class:`ScreenshotUnavailable` naming what to install, and the flight goes on.
"""

from __future__ import annotations

import os
import pathlib
import shutil
import tempfile

from .report.page import VIEW_SCREENSHOT as SCREENSHOT_NAME  # noqa: F401 - re-exported: the file the report embeds

try:  # the dev extra has it; a flight without it only loses the picture
    from selenium import webdriver
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support.ui import WebDriverWait
except ImportError:
    webdriver = None

#: the browser binaries searched for, in order (Debian, then other distributions' names)
CHROMIUM_NAMES = ("chromium", "chromium-browser", "google-chrome")
CHROMEDRIVER_NAMES = ("chromedriver",)
#: a page that shows no drone within this long is photographed as it is (s)
PAGE_WAIT_S = 30.0
#: a page the size of a laptop screen: the top view, the table and the photos fit (px)
WINDOW = (1400, 1000)
CHROMIUM_FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--no-first-run",
                  "--disable-dev-shm-usage", f"--window-size={WINDOW[0]},{WINDOW[1]}")


class ScreenshotUnavailable(RuntimeError):
    """No browser, driver or Selenium on this machine: says which to install."""


def _find(names: tuple[str, ...], env: str) -> str | None:
    if os.environ.get(env):
        return os.environ[env]
    return next((p for p in map(shutil.which, names) if p), None)


def browser() -> tuple[str, str]:
    """(chromium, chromedriver) paths; ``SKYNET_CHROMIUM`` / ``SKYNET_CHROMEDRIVER`` override."""
    if webdriver is None:
        raise ScreenshotUnavailable("selenium is not installed (pip install 'skynet[dev]')")
    chromium = _find(CHROMIUM_NAMES, "SKYNET_CHROMIUM")
    driver = _find(CHROMEDRIVER_NAMES, "SKYNET_CHROMEDRIVER")
    if chromium is None or driver is None:
        missing = " and ".join(n for n, p in (("chromium", chromium), ("chromedriver", driver)) if p is None)
        raise ScreenshotUnavailable(f"{missing} not found (Debian: apt install chromium chromium-driver)")
    return chromium, driver


def capture(url: str, out: pathlib.Path, n_uavs: int) -> pathlib.Path:
    """Load ``url`` and save the page to ``out`` once ``n_uavs`` markers are drawn (blocking)."""
    chromium, chromedriver = browser()
    with tempfile.TemporaryDirectory(prefix="skynet-shot-") as profile:
        opts = webdriver.ChromeOptions()
        opts.binary_location = chromium
        for f in CHROMIUM_FLAGS:
            opts.add_argument(f)
        opts.add_argument(f"--user-data-dir={profile}")
        driver = webdriver.Chrome(options=opts, service=webdriver.ChromeService(executable_path=chromedriver))
        try:
            driver.get(url)
            try:
                WebDriverWait(driver, PAGE_WAIT_S).until(
                    lambda d: len(d.find_elements(By.CSS_SELECTOR, "#g-uavs [data-uav-id]")) >= n_uavs)
            except Exception:  # noqa: BLE001 - a page without its drones is still worth showing
                pass
            out.parent.mkdir(parents=True, exist_ok=True)
            if not driver.save_screenshot(str(out)):
                raise ScreenshotUnavailable(f"chromium saved no screenshot of {url}")
        finally:
            driver.quit()
    return out
