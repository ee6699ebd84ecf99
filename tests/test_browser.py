"""Open every page of the built book in headless Chromium, as a reader would.

Checks, per page: no error output from a cell, every image loaded, every piece
of math rendered by (local) MathJax, and no request leaving this machine.
Keeps a screenshot of each page under ``_build/screenshots/``. Needs the book
built (``make html``) and Debian's Chromium; without a browser the test is
skipped, except in CI (``CI=true``), where it is required.
"""

from __future__ import annotations

import functools
import http.server
import os
import shutil
import threading
from pathlib import Path
from urllib.parse import urlparse

import pytest

from lunarlab.book import ROOT, toc_files

HTML = ROOT / "_build" / "html"
SHOTS = ROOT / "_build" / "screenshots"
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
FLAGS = ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync"]

if CHROMIUM is None:
    reason = "browser test skipped: no Chromium installed (apt-get install chromium)"
    if os.environ.get("CI"):
        pytest.fail("CI requires the browser test, but " + reason, pytrace=False)
    pytest.skip(reason, allow_module_level=True)


@pytest.fixture(scope="module")
def server():
    if not (HTML / "index.html").exists():
        pytest.fail("the book is not built: run `make html` first", pytrace=False)
    handler = functools.partial(_QuietHandler, directory=str(HTML))
    httpd = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    thread = threading.Thread(target=httpd.serve_forever, daemon=True)
    thread.start()
    yield f"http://127.0.0.1:{httpd.server_address[1]}"
    httpd.shutdown()


class _QuietHandler(http.server.SimpleHTTPRequestHandler):
    def log_message(self, *args):
        pass


@pytest.fixture(scope="module")
def browser():
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=FLAGS)
        yield b
        b.close()


ERROR_SELECTORS = [".output.traceback", ".output.error", ".cell_output .stderr",
                   ".system-message", ".problematic"]


@pytest.mark.parametrize("page_file", toc_files())
def test_page(page_file, server, browser):
    SHOTS.mkdir(parents=True, exist_ok=True)
    path = HTML / f"{page_file}.html"
    assert path.exists(), f"{page_file} is in _toc.yml but {path} was not built"
    page = browser.new_page(viewport={"width": 1280, "height": 900})
    outside = []

    def guard(route):
        host = urlparse(route.request.url).hostname
        if host not in ("127.0.0.1", "localhost") and not route.request.url.startswith("data:"):
            outside.append(route.request.url)
            return route.abort()
        return route.continue_()

    page.route("**/*", guard)
    failed = []
    page.on("requestfailed", lambda r: failed.append(r.url))
    page.goto(f"{server}/{page_file}.html", wait_until="networkidle")

    # Math: wait for MathJax (served from _static), then every math node must hold its output.
    n_math = page.locator(".math").count()
    if n_math:
        page.wait_for_function("() => window.MathJax && MathJax.startup && MathJax.startup.promise")
        page.evaluate("() => MathJax.startup.promise")
        rendered = page.locator(".math mjx-container").count()
        assert rendered >= n_math, f"{page_file}: {rendered} of {n_math} math nodes rendered"
        assert page.locator("mjx-merror").count() == 0, f"{page_file}: MathJax reported an error"

    for selector in ERROR_SELECTORS:
        n = page.locator(selector).count()
        assert n == 0, f"{page_file}: {n} element(s) matching {selector}: " + \
            (page.locator(selector).first.inner_text()[:500] if n else "")
    assert "Traceback (most recent call last)" not in page.inner_text("body"), f"{page_file}: a traceback is shown"

    broken = page.evaluate(
        "() => Array.from(document.images).filter(i => !(i.complete && i.naturalWidth > 0)).map(i => i.src)")
    assert not broken, f"{page_file}: images that did not load: {broken}"
    n_figures = page.locator(".cell_output img").count()
    source = (ROOT / f"{page_file}.md").read_text()
    if "plots." in source:
        assert n_figures > 0, f"{page_file} draws figures but none is on the page"

    page.screenshot(path=str(SHOTS / f"{Path(page_file).name}.png"), full_page=True)
    page.close()
    assert not outside, f"{page_file} tried to reach the network: {outside}"
    assert not failed, f"{page_file}: requests that failed: {failed}"
