"""The teaching notebook in a real JupyterLab, in a real browser: sliders, optimise, animation.

Starts a JupyterLab server on a copy of ``notebooks/00_explore.ipynb``, opens it in headless
Chromium (Debian's package, driven by Playwright with ``executable_path``; no browser is
downloaded), runs all cells, checks that the code is hidden, that the widgets and the figure
render side by side in one screen, moves a slider (the figure is redrawn), presses
"optimise", plays the scan animation (the frame advances, the figure changes) and turns on
the fixed-spot comparison.  Skips with the reason where Chromium, Playwright or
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

import numpy as np
import pytest
from _browser import chromium_path

CHROMIUM = chromium_path()
REPO = Path(__file__).resolve().parents[1]

pytestmark = [
    pytest.mark.skipif(
        CHROMIUM is None, reason="Chromium is missing (apt-get install -y chromium)"
    ),
    pytest.mark.deadline(240),
    pytest.mark.browser,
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


def test_widgets_render_and_redraw(lab, browser):
    # The session's browser (tests/_browser.py): a second sync_playwright() in the same
    # process fails while that one runs ("Sync API inside the asyncio loop"), which it does
    # once a report test has run first in this worker.
    sync_api = pytest.importorskip("playwright.sync_api", reason="playwright is missing")
    base, token, tmp = lab
    context = browser.new_context(viewport={"width": 1400, "height": 1000})
    try:
        page = context.new_page()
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
            sliders.nth(10).wait_for(state="attached", timeout=120_000)  # 11th: a hidden tab
        except Exception:
            page.screenshot(path=str(tmp / "failed.png"))  # pytest keeps tmp: look at it
            if os.environ.get("VSIBF_SCREENSHOT_DIR"):
                shutil.copy(tmp / "failed.png", Path(os.environ["VSIBF_SCREENSHOT_DIR"]))
            raise  # 7 apertures + speed, width, rate + the animation's frame
        assert sliders.count() == 11
        # The code is hidden (hide-input, collapsed in JupyterLab): no Python on the screen.
        assert page.locator(".jp-InputPlaceholder").count() >= 3
        assert page.get_by_text("import ipywidgets as widgets").count() == 0
        out_img = page.locator(".jp-OutputArea-output img").first
        out_img.wait_for(timeout=60_000)
        before = out_img.get_attribute("src")
        assert page.evaluate("(i) => i.naturalWidth", out_img.element_handle()) > 300
        # Sliders beside the plot, both in one 1400 x 900 screen.
        panel = page.locator(".widget-vbox", has=page.locator(".widget-slider")).first
        panel.scroll_into_view_if_needed()
        pb, ib = panel.bounding_box(), out_img.bounding_box()
        assert pb["height"] <= 900 and ib["height"] <= 900, (pb, ib)
        assert ib["x"] >= pb["x"] + pb["width"] - 5 and abs(ib["y"] - pb["y"]) < 200, (pb, ib)
        # Shown once: no static copy of the figure besides the app's.
        assert page.locator(".jp-OutputArea-output img").count() == 2  # line tab + scan tab
        out_img.scroll_into_view_if_needed()
        page.screenshot(path=str(tmp / "lab.png"), full_page=False)
        if os.environ.get("VSIBF_SCREENSHOT_DIR"):  # keep the screenshot for a human to look at
            shutil.copy(tmp / "lab.png", Path(os.environ["VSIBF_SCREENSHOT_DIR"]) / "lab.png")
        changed = (
            "([sel, old]) => { const im = document.querySelectorAll(sel)[0];"
            " return im && im.getAttribute('src') !== old; }"
        )
        img_sel = ".jp-OutputArea-output img"
        # Move the first aperture slider by keyboard; the figure must be redrawn.
        handle = page.locator(".widget-slider .noUi-handle").first
        handle.focus()
        for _ in range(6):
            handle.press("ArrowLeft")
        page.wait_for_function(changed, arg=[img_sel, before], timeout=60_000)
        # optimise: the solver's profile joins the hand-set one.
        before = out_img.get_attribute("src")
        page.get_by_role("button", name="optimise").click()
        page.get_by_text("optimiser: RMSD").wait_for(timeout=60_000)
        page.wait_for_function(changed, arg=[img_sel, before], timeout=60_000)
        # The scan tab: play advances the frame and redraws the moving spot.
        page.get_by_role("tab", name="scan").click()
        scan_img = page.locator(".jp-OutputArea-output img").nth(1)
        scan_img.wait_for(state="visible", timeout=30_000)
        before_scan = scan_img.get_attribute("src")
        page.locator(".widget-play button").first.click()
        page.wait_for_function(
            "(old) => { const im = document.querySelectorAll('.jp-OutputArea-output img')[1];"
            " return im && im.getAttribute('src') !== old; }",
            arg=before_scan,
            timeout=60_000,
        )
        readout = page.locator(".widget-readout").last
        page.wait_for_function(
            "(el) => parseInt(el.textContent) >= 2", arg=readout.element_handle(), timeout=60_000
        )
        page.locator(".widget-play button").nth(1).click()  # stop (back to frame 0)
        page.wait_for_timeout(3_000)  # let the queued frames' redraws land
        # The toggle adds the fixed-spot, variable-speed scan beside it.
        before_scan = scan_img.get_attribute("src")
        width = page.evaluate("(i) => i.naturalWidth", scan_img.element_handle())
        page.get_by_role("button", name="+ fixed spot, variable speed").click()
        try:
            page.get_by_text("; fixed spot:").wait_for(timeout=120_000)
            page.wait_for_function(
                "(old) => { const im = document.querySelectorAll('.jp-OutputArea-output img')[1];"
                " return im && im.getAttribute('src') !== old; }",
                arg=before_scan,
                timeout=60_000,
            )
        except Exception:
            page.screenshot(path=str(tmp / "failed.png"))
            if os.environ.get("VSIBF_SCREENSHOT_DIR"):
                shutil.copy(tmp / "failed.png", Path(os.environ["VSIBF_SCREENSHOT_DIR"]))
            raise
        assert page.evaluate("(i) => i.naturalWidth", scan_img.element_handle()) == width
        page.screenshot(path=str(tmp / "scan.png"), full_page=False)
        if os.environ.get("VSIBF_SCREENSHOT_DIR"):
            shutil.copy(tmp / "scan.png", Path(os.environ["VSIBF_SCREENSHOT_DIR"]) / "scan.png")
    finally:
        context.close()
    # The screenshot is not blank: many distinct colours (figure + widgets).
    from PIL import Image

    im = Image.open(tmp / "lab.png").convert("RGB").resize((350, 250))
    assert len(np.unique(np.asarray(im).reshape(-1, 3), axis=0)) > 50
