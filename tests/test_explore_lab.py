"""The teaching notebook in a real JupyterLab, in a real browser: the sliders render and redraw.

Starts a JupyterLab server on a copy of ``notebooks/00_explore.ipynb``, opens it in headless
Chromium (Debian's package, driven by Playwright with ``executable_path``; no browser is
downloaded), runs all cells, checks that the widgets and the figure render, moves a slider
and checks that the figure is redrawn.  Skips with the reason where Chromium, Playwright or
JupyterLab is missing (``apt-get install -y chromium``; ``make lab`` installs JupyterLab).
"""

import os
import shutil
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import pytest
from _browser import CHROMIUM_FLAGS, chromium_path

CHROMIUM = chromium_path()
REPO = Path(__file__).resolve().parents[1]
# Playwright adds --headless itself.
FLAGS = [f for f in CHROMIUM_FLAGS if f != "--headless"]

pytestmark = [
    pytest.mark.skipif(
        CHROMIUM is None, reason="Chromium is missing (apt-get install -y chromium)"
    ),
    pytest.mark.deadline(240),
]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def lab(tmp_path):
    pytest.importorskip("jupyterlab", reason="JupyterLab is missing (make lab installs it)")
    nb_dir = tmp_path / "notebooks"
    nb_dir.mkdir()
    shutil.copy(REPO / "notebooks" / "00_explore.ipynb", nb_dir / "00_explore.ipynb")
    port, token = _free_port(), "vsibf-test"
    env = dict(
        os.environ,
        JUPYTER_CONFIG_DIR=str(tmp_path / "cfg"),
        JUPYTER_RUNTIME_DIR=str(tmp_path / "rt"),
    )
    log = open(tmp_path / "lab.log", "w")
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "jupyter",
            "lab",
            "--no-browser",
            "--allow-root",
            f"--port={port}",
            f"--ServerApp.token={token}",
            f"--ServerApp.root_dir={nb_dir}",
            "--ServerApp.disable_check_xsrf=True",
            "--LabApp.news_url=",
            "--LabApp.check_for_updates_class=jupyterlab.NeverCheckForUpdate",
        ],
        stdout=log,
        stderr=subprocess.STDOUT,
        env=env,
    )
    base = f"http://127.0.0.1:{port}"
    try:
        for _ in range(120):
            try:
                urllib.request.urlopen(f"{base}/api/status?token={token}", timeout=1)
                break
            except OSError:
                time.sleep(0.5)
        else:
            pytest.fail(f"JupyterLab did not start: {(tmp_path / 'lab.log').read_text()[-2000:]}")
        yield base, token, tmp_path
    finally:
        proc.terminate()
        proc.wait(timeout=30)
        log.close()


def test_widgets_render_and_redraw(lab):
    sync_api = pytest.importorskip("playwright.sync_api", reason="playwright is missing")
    base, token, tmp = lab
    with sync_api.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=FLAGS)
        page = browser.new_page(viewport={"width": 1400, "height": 1000})
        page.goto(f"{base}/lab/tree/00_explore.ipynb?token={token}")
        page.wait_for_selector(".jp-Notebook", timeout=60_000)
        # Wait for the kernel, then Run > Run All Cells (again if the kernel was not ready).
        page.get_by_text("Python 3 (ipykernel) | Idle").wait_for(timeout=90_000)
        ran = (
            "() => [...document.querySelectorAll('.jp-InputArea-prompt')]"
            ".some(e => /\\d/.test(e.textContent))"
        )
        for _ in range(3):
            page.get_by_role("menuitem", name="Run", exact=True).click()
            page.get_by_role("menuitem", name="Run All Cells", exact=True).click()
            try:
                page.wait_for_function(ran, timeout=20_000)
                break
            except sync_api.TimeoutError:
                continue
        sliders = page.locator(".widget-slider")
        try:
            sliders.nth(9).wait_for(timeout=120_000)
        except Exception:
            page.screenshot(path=str(tmp / "failed.png"))  # pytest keeps tmp: look at it
            raise  # 7 apertures + speed, width, rate
        assert sliders.count() == 10
        out_img = page.locator(".jp-OutputArea-output img").last
        out_img.wait_for(timeout=60_000)
        before = out_img.get_attribute("src")
        assert page.evaluate("(i) => i.naturalWidth", out_img.element_handle()) > 300
        out_img.scroll_into_view_if_needed()
        page.screenshot(path=str(tmp / "lab.png"), full_page=False)
        if os.environ.get("VSIBF_SCREENSHOT_DIR"):  # keep the screenshot for a human to look at
            shutil.copy(tmp / "lab.png", Path(os.environ["VSIBF_SCREENSHOT_DIR"]) / "lab.png")
        # Move the first aperture slider by keyboard; the figure must be redrawn.
        handle = page.locator(".widget-slider .noUi-handle").first
        handle.focus()
        for _ in range(6):
            handle.press("ArrowLeft")
        page.wait_for_function(
            "(old) => { const im = [...document.querySelectorAll('.jp-OutputArea-output img')]"
            ".pop(); return im && im.getAttribute('src') !== old; }",
            arg=before,
            timeout=60_000,
        )
        browser.close()
    # The screenshot is not blank: many distinct colours (figure + widgets).
    from PIL import Image

    im = Image.open(tmp / "lab.png").convert("RGB").resize((350, 250))
    assert len(set(im.getdata())) > 50
