"""The web viewer in a real browser: `view --web` loads in headless Chromium, shows the run, and
no request from the page leaves the machine.

Needs Debian's chromium and chromium-driver and the selenium package; .ci/run installs them.
Without them the test is skipped locally and fails in CI (the CI variable is set). Chromium runs
with every host name but 127.0.0.1 unresolvable, so the test itself never reaches outside
whatever the page tries; the assertions check that the page's own policy refused those requests.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from urllib.parse import urlsplit

import numpy as np
import pytest
from PIL import Image

from pipeline.sinks.recording import ASSEMBLED_COLOR, ROBOT_TRAIL_COLOR
from pipeline.sinks.viewers import free_port

CHROMIUM, DRIVER = shutil.which("chromium"), shutil.which("chromedriver")


@pytest.fixture(scope="module")
def browser_tools():
    try:
        import selenium  # noqa: F401
    except ImportError:
        selenium = None
    if CHROMIUM is None or DRIVER is None or selenium is None:
        msg = "headless Chromium is missing (apt-get install chromium chromium-driver; pip install selenium)"
        if os.environ.get("CI"):
            pytest.fail(msg + ": .ci/run must install it")
        pytest.skip(msg + "; CI runs this test")


@pytest.fixture(scope="module")
def recorded_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("web") / "smoke"
    r = subprocess.run([sys.executable, "-m", "pipeline", "simulate", "--study", "smoke", "--run", "a-00",
                        "--out", str(out), "-q"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    return out / "a-00"


def _wait_port(port: int, proc: subprocess.Popen, timeout: float = 60) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            pytest.fail(f"the viewer exited: {proc.stderr.read() if proc.stderr else ''}")
        try:
            socket.create_connection(("127.0.0.1", port), timeout=0.2).close()
            return
        except OSError:
            time.sleep(0.2)
    pytest.fail(f"nothing listens on port {port}")


def _has(img: np.ndarray, rgb: tuple[int, ...], tol: int = 40, min_pixels: int = 200) -> bool:
    return int((np.abs(img.astype(int) - np.array(rgb[:3])).max(axis=2) <= tol).sum()) >= min_pixels


def test_view_web_renders_in_chromium_and_stays_on_this_machine(browser_tools, recorded_run, tmp_path):
    from selenium import webdriver
    from selenium.webdriver.chrome.options import Options
    from selenium.webdriver.chrome.service import Service

    port, web = free_port(), free_port()
    proc = subprocess.Popen([sys.executable, "-m", "pipeline", "view", str(recorded_run), "--web", "--port", str(port),
                             "--web-port", str(web)], stderr=subprocess.PIPE, text=True, start_new_session=True)
    driver = None
    try:
        line = proc.stderr.readline()
        assert line.startswith("web viewer: http://127.0.0.1:"), line
        url = line.split("web viewer: ", 1)[1].split()[0]
        _wait_port(web, proc)
        opts = Options()
        for arg in ("--headless=new", "--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
                    "--window-size=1280,800", "--host-resolver-rules=MAP * ~NOTFOUND, EXCLUDE 127.0.0.1"):
            opts.add_argument(arg)
        opts.binary_location = CHROMIUM
        opts.set_capability("goog:loggingPrefs", {"performance": "ALL"})
        driver = webdriver.Chrome(service=Service(DRIVER), options=opts)
        driver.get(url)
        # the wasm bundle takes ~20 s on 2 cores; wait for the run's colours, not a fixed delay
        img = None
        deadline = time.monotonic() + 180
        while time.monotonic() < deadline:
            time.sleep(3)
            img = np.asarray(Image.open(io.BytesIO(driver.get_screenshot_as_png())).convert("RGB"))
            if _has(img, ASSEMBLED_COLOR) and _has(img, ROBOT_TRAIL_COLOR, tol=60):
                break
        assert img is not None
        Image.fromarray(img).save(tmp_path / "web.png")
        assert _has(img, ASSEMBLED_COLOR), "the assembled parts never showed (blank or unloaded page)"
        assert _has(img, ROBOT_TRAIL_COLOR, tol=60), "the robot's trail never showed"
        assert img.std() > 10
        sent, blocked = {}, set()
        for entry in driver.get_log("performance"):
            msg = json.loads(entry["message"])["message"]
            if msg["method"] == "Network.requestWillBeSent":
                sent[msg["params"]["requestId"]] = msg["params"]["request"]["url"]
            elif msg["method"] == "Network.loadingFailed" and (
                    msg["params"].get("blockedReason") in ("csp", "content-type")
                    or "CSP" in msg["params"].get("errorText", "")):
                blocked.add(msg["params"]["requestId"])
        hosts = {rid: urlsplit(u).hostname for rid, u in sent.items() if u.startswith(("http:", "https:", "ws"))}
        outside = sorted({f"{hosts[r]}" for r in hosts if hosts[r] not in ("127.0.0.1", "localhost") and r not in blocked})
        assert hosts, "no request was logged"
        assert outside == [], f"the page sent requests off this machine: {outside}"
    finally:
        if driver is not None:
            driver.quit()
        # Ctrl-C, as a user would (the command stops the viewer it started), then the whole group:
        # a SIGKILL of the command alone left its rerun server running, spinning a core for the
        # rest of the test session
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=30)
        finally:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.pid, signal.SIGKILL)
