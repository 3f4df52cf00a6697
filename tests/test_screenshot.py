"""`disk-assembly view RUN --screenshot FILE.png` renders a recording headless, and not blank.

Needs xvfb-run and a software renderer (Mesa llvmpipe); .ci/run installs them. Without them the
test is skipped locally, and fails in CI (the CI variable is set), so CI cannot skip it silently.
"""

from __future__ import annotations

import os
import shutil

import numpy as np
import pytest
from PIL import Image
from typer.testing import CliRunner

from pipeline.cli import app

runner = CliRunner()


@pytest.fixture(scope="module")
def xvfb():
    if shutil.which("xvfb-run") is None:
        if os.environ.get("CI"):
            pytest.fail("xvfb-run is missing on CI: .ci/run must install xvfb xauth mesa-vulkan-drivers "
                        "libgl1-mesa-dri libegl1 libvulkan1")
        pytest.skip("xvfb-run is not installed (apt-get install xvfb xauth mesa-vulkan-drivers libgl1-mesa-dri "
                    "libegl1 libvulkan1); CI runs this test")


def test_headless_screenshot_is_not_blank(xvfb, tmp_path):
    out = tmp_path / "smoke"
    r = runner.invoke(app, ["simulate", "--study", "smoke", "--goal", "a", "--starts", "1", "--out", str(out), "-q"])
    assert r.exit_code == 0, r.output
    png = tmp_path / "shots" / "a-00.png"
    r = runner.invoke(app, ["view", str(out / "a-00"), "--screenshot", str(png), "--size", "1280x720"])
    assert r.exit_code == 0, r.output
    assert [p.name for p in png.parent.iterdir()] == ["a-00.png"]  # no temporary file left
    img = np.asarray(Image.open(png).convert("RGB"))
    h, w, _ = img.shape
    assert w >= 1280 and h >= 720
    background = np.median(img.reshape(-1, 3), axis=0)
    differs = np.abs(img.astype(int) - background).sum(axis=2) > 30
    assert differs.mean() > 0.05, "the screenshot is (nearly) one colour"
    assert len(np.unique(img.reshape(-1, 3), axis=0)) > 200
    # the workspace (left) shows the parts: green (assembled) or the mode colours, not only the background
    left = img[h // 10 : 9 * h // 10, : w // 2]
    green = (left[..., 1] > 150) & (left[..., 0] < 120) & (left[..., 2] < 140)
    assert green.sum() > 500, "no assembled (green) parts in the workspace view"


def test_several_runs_screenshot_waits_for_loading_and_shows_the_list(tmp_path):
    """`view STUDY_DIR --screenshot`: a headless viewer (software Vulkan, no X display) is shot once
    it reports nothing left loading, with a run shown and the recordings list open."""
    out = tmp_path / "smoke"
    r = runner.invoke(app, ["simulate", "--study", "smoke", "--starts", "2", "--out", str(out), "-q"])
    assert r.exit_code == 0, r.output
    png = tmp_path / "shots" / "study.png"
    r = runner.invoke(app, ["view", str(out), "--goal", "a", "--screenshot", str(png), "--size", "1400x800"])
    if r.exit_code != 0 and "software Vulkan" in r.output and not os.environ.get("CI"):
        # the viewer listens, then panics without a render context: one line, not a ConnectionError traceback
        assert r.exit_code == 2 and len(r.stderr.strip().splitlines()) == 1, r.output
        assert not png.parent.exists() or not list(png.parent.iterdir())
        pytest.skip("no software Vulkan (mesa-vulkan-drivers); CI runs this test")
    assert r.exit_code == 0, r.output
    assert [p.name for p in png.parent.iterdir()] == ["study.png"]
    img = np.asarray(Image.open(png).convert("RGB"))
    h, w, _ = img.shape
    assert (w, h) == (1400, 800)  # --size holds for several runs too (the headless viewer renders at scale 1)
    workspace = img[h // 10 : 9 * h // 10, w // 8 : w // 2]
    green = (workspace[..., 1] > 150) & (workspace[..., 0] < 120) & (workspace[..., 2] < 140)
    assert green.sum() > 500, "no assembled (green) parts: no run was shown"
    panel = img[h // 20 : h // 2, : w // 10]  # the recordings list, top left
    assert len(np.unique(panel.reshape(-1, 3), axis=0)) > 20, "the recordings list is not shown"
