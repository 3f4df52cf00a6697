"""The web viewer in a real browser, on a catalog server: `serve --web`, loaded in headless
Chromium (Debian's chromium + chromium-driver, driven by selenium), shot once data shows
(`view --web` and the page's network policy: tests/test_browser.py).

The browser is told that no host but 127.0.0.1 resolves (`--host-resolver-rules`), so the test
also shows that the page works with nothing leaving the machine. Skipped locally without
chromium/chromedriver/selenium; on CI (the CI variable set) it fails instead.
"""

from __future__ import annotations

import contextlib
import io
import os
import shutil
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from PIL import Image
from typer.testing import CliRunner

from pipeline.cli import app
from tests.test_recording import free_port, wait_listening

runner = CliRunner()
pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def browser():
    try:
        from selenium import webdriver
        from selenium.webdriver.chrome.service import Service
    except ImportError:
        webdriver = None
    exe, driver = shutil.which("chromium"), shutil.which("chromedriver")
    if webdriver is None or exe is None or driver is None:
        if os.environ.get("CI"):
            pytest.fail("the browser test needs chromium and chromium-driver (.ci/run installs them) and selenium")
        pytest.skip("needs chromium, chromium-driver and selenium")
    opts = webdriver.ChromeOptions()
    opts.binary_location = exe
    for flag in ("--headless=new", "--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
                 "--window-size=1600,900", "--host-resolver-rules=MAP * ~NOTFOUND, EXCLUDE 127.0.0.1"):
        opts.add_argument(flag)
    drv = webdriver.Chrome(service=Service(driver), options=opts)
    yield drv
    drv.quit()


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    out = tmp_path_factory.mktemp("web") / "smoke"
    r = runner.invoke(app, ["simulate", "--study", "smoke", "--goal", "a", "--starts", "1", "--out", str(out), "-q"])
    assert r.exit_code == 0, r.output
    return out


def shot_until(drv, ok, timeout=180.0):
    """Screenshots until ``ok(image)`` (the wasm viewer needs ~20-40 s on 2 cores)."""
    t0 = time.monotonic()
    while True:
        img = np.asarray(Image.open(io.BytesIO(drv.get_screenshot_as_png())).convert("RGB"))
        if ok(img) or time.monotonic() - t0 > timeout:
            return img
        time.sleep(2)


def green_parts(img) -> int:
    h, w, _ = img.shape
    left = img[h // 10 : 9 * h // 10, : w // 2]
    return int(((left[..., 1] > 150) & (left[..., 0] < 120) & (left[..., 2] < 140)).sum())


def start(*args):
    return subprocess.Popen([sys.executable, "-m", "pipeline", *map(str, args)], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True)


def stop(proc):
    """Ctrl-C, as a user would: the command stops the viewer it started; then the whole group."""
    proc.send_signal(signal.SIGINT)
    try:
        proc.wait(timeout=30)
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)


def test_serve_web_renders_in_chromium(browser, study):
    port, web = free_port(), free_port()
    proc = start("serve", study, "--port", port, "--web", "--web-port", web)
    try:
        wait_listening(web, timeout=60)
        browser.get(f"http://127.0.0.1:{web}/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A{port}")
        img = shot_until(browser, lambda im: len(np.unique(im.reshape(-1, 3), axis=0)) > 200, timeout=120)
    finally:
        stop(proc)
    assert len(np.unique(img.reshape(-1, 3), axis=0)) > 200, "the page is (nearly) one colour"
