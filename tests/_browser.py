"""Headless Chromium for the tests: Debian's ``chromium`` driven by ``playwright``.

Install the browser with ``apt-get install -y chromium`` (binary ``/usr/bin/chromium``;
``VSIBF_CHROMIUM`` names another).  Never ``playwright install``: it downloads a browser
build of its own.  Where Chromium (or playwright) is missing, the fixtures skip with the
reason.

Reusable pieces (the report test uses them; a JupyterLab widgets test can too):

- :func:`chromium_path`, :data:`CHROMIUM_FLAGS`;
- fixture ``browser`` (session): a launched playwright ``Browser``;
- :func:`offline_page`: a page whose requests to anything but local files, ``data:`` and
  the given local hosts are blocked and recorded (``page.blocked``);
- :func:`image_report`, :func:`image_pixels`: do the ``<img>`` elements load and show
  something (``naturalWidth``, non-white fraction and spread of the rendered pixels);
- :func:`broken_links`: local ``href``/``src`` targets (and ``#fragments``) that do not exist.
"""

from __future__ import annotations

import contextlib
import io
import os
import shutil
from collections.abc import Iterator
from pathlib import Path
from urllib.parse import unquote, urlparse

import pytest

#: Flags that work on this kind of machine (as root, closed network).
CHROMIUM_FLAGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
)


def chromium_path() -> str | None:
    """The Chromium binary: ``$VSIBF_CHROMIUM``, ``chromium`` on the PATH, or None."""
    env = os.environ.get("VSIBF_CHROMIUM")
    if env:
        return env if Path(env).is_file() else None
    return shutil.which("chromium") or (
        "/usr/bin/chromium" if Path("/usr/bin/chromium").is_file() else None
    )


def skip_reason() -> str | None:
    """Why the browser tests cannot run here, or None."""
    if chromium_path() is None:
        return "Chromium not found: apt-get install -y chromium (Debian), or set VSIBF_CHROMIUM"
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        return "playwright not installed: pip install -e '.[test]'"
    return None


@pytest.fixture(scope="session")
def browser():
    """A headless Chromium (playwright ``Browser``) for the whole session; skips if missing."""
    reason = skip_reason()
    if reason:
        pytest.skip(reason)
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        b = pw.chromium.launch(
            executable_path=chromium_path(), args=list(CHROMIUM_FLAGS[1:]), headless=True
        )
        try:
            yield b
        finally:
            b.close()


@contextlib.contextmanager
def offline_page(
    browser, *, allow_hosts: tuple[str, ...] = ("localhost", "127.0.0.1"), **context_kw
) -> Iterator:
    """A new page that may load only ``file:``/``data:``/``blob:`` URLs and ``allow_hosts``.

    Other requests are aborted and their URLs appended to ``page.blocked``.
    """
    context = browser.new_context(**context_kw)
    page = context.new_page()
    page.blocked = []

    def route(r):
        url = urlparse(r.request.url)
        if url.scheme in ("file", "data", "blob") or url.hostname in allow_hosts:
            r.continue_()
        else:
            page.blocked.append(r.request.url)
            r.abort()

    page.route("**/*", route)
    try:
        yield page
    finally:
        context.close()


_IMAGES_JS = """() => Array.from(document.images).map(i => {
    const r = i.getBoundingClientRect();
    return {src: i.getAttribute('src').slice(0, 80), complete: i.complete,
            naturalWidth: i.naturalWidth, naturalHeight: i.naturalHeight,
            width: r.width, height: r.height};
})"""


def image_report(page) -> list[dict]:
    """Every ``<img>`` of the page: src (first 80 characters), complete, natural and shown size."""
    return page.evaluate(_IMAGES_JS)


def image_pixels(page, *, limit: int | None = None) -> list[dict]:
    """Screenshot each ``<img>`` as rendered and measure it.

    Returns, per image, ``nonwhite`` (fraction of pixels with any channel below 240) and
    ``std`` (standard deviation of the grey levels, 0-255): a blank or failed image has
    both near 0.
    """
    import numpy as np
    from PIL import Image

    stats = []
    images = page.locator("img")
    n = images.count() if limit is None else min(limit, images.count())
    for k in range(n):
        img = images.nth(k)
        img.scroll_into_view_if_needed()
        png = img.screenshot()
        a = np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=float)
        grey = a.mean(axis=2)
        stats.append(
            {
                "src": (img.get_attribute("src") or "")[:80],
                "nonwhite": float((a.min(axis=2) < 240).mean()),
                "std": float(grey.std()),
                "size": grey.shape,
            }
        )
    return stats


_LINKS_JS = """() => {
    const out = [];
    for (const el of document.querySelectorAll('[href], [src]')) {
        const attr = el.hasAttribute('href') ? 'href' : 'src';
        const raw = el.getAttribute(attr);
        if (raw.startsWith('data:')) continue;
        out.push({tag: el.tagName.toLowerCase(), raw: raw, url: el[attr]});
    }
    return out;
}"""


def broken_links(page) -> list[str]:
    """Local links and resources of the page that do not resolve.

    A ``file:`` target must exist; a ``#fragment`` must name an element id of the target
    page (for the current page, checked in its DOM).  Remote links are listed as broken
    too unless they are plain hyperlinks (``<a>``), which a reader may follow.
    """
    here = urlparse(page.url)
    bad = []
    ids_here = set(page.evaluate("() => Array.from(document.querySelectorAll('[id]'), e => e.id)"))
    for link in page.evaluate(_LINKS_JS):
        url = urlparse(link["url"])
        if url.scheme != "file":
            if link["tag"] != "a":
                bad.append(f"remote {link['tag']} {link['raw']}")
            continue
        path = Path(unquote(url.path))
        if not path.exists():
            bad.append(f"missing {link['raw']}")
            continue
        if url.fragment:
            # Browsers match the fragment as written, then percent-decoded (nbconvert's
            # heading ids are themselves percent-encoded).
            frags = {url.fragment, unquote(url.fragment)}
            if url.path == here.path:
                ok = bool(frags & ids_here)
            else:
                text = path.read_text(encoding="utf-8", errors="replace")
                ok = any(f'id="{f}"' in text or f"id='{f}'" in text for f in frags)
            if not ok:
                bad.append(f"missing anchor {link['raw']}")
    return bad
