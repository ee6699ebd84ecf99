"""Open every page of the built book in headless Chromium, as a reader would.

Checks, per page: no error output from a cell, no progress-bar (tqdm) lines in
any cell output, every exercise with its stub, its hidden solution and its
check, every image loaded, every piece of math rendered by (local) MathJax,
and no request leaving this machine.
Keeps a screenshot of each page under ``_build/screenshots/``. Needs the book
built (``make html``) and Debian's Chromium; without a browser the test is
skipped, except in CI (``CI=true``), where it is required.
"""

from __future__ import annotations

import functools
import http.server
import os
import re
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


# A tqdm bar line: "45%|####5     | 45/100 [00:01<00:01, 40.0it/s]" (or its pieces).
TQDM_LINE = re.compile(r"\d{1,3}%\|[^\n]*\||\[\d+:\d\d(?::\d\d)?<\d+:\d\d|\d(?:it/s|s/it)\]")


def tqdm_lines(outputs: list[str]) -> list[str]:
    """The lines of cell outputs that look like a tqdm progress bar."""
    return [line for text in outputs for line in text.splitlines() if TQDM_LINE.search(line)]


# In document order: every exercise, solution and code cell, with what a reader sees of it.
_EXERCISE_BLOCKS_JS = """() => Array.from(document.querySelectorAll(
    'div.exercise, div.solution, div.cell')).map(el => ({
  kind: el.matches('div.exercise') ? 'exercise' : el.matches('div.solution') ? 'solution' : 'cell',
  id: el.id || '',
  inSolution: !!(el.parentElement && el.parentElement.closest('div.solution')),
  source: (el.querySelector('.cell_input') || {innerText: ''}).innerText,
  solutionCode: el.matches('div.solution') ? Array.from(el.querySelectorAll('.cell_input'))
      .map(c => c.textContent).join('\\n') : '',
  solutionShown: el.matches('div.solution') ? Array.from(el.querySelectorAll('.cell_input'))
      .some(c => getComputedStyle(c).visibility !== 'hidden' && c.getClientRects().length > 0
                 && c.offsetHeight > 0) : false,
}))"""


def exercise_problems(blocks: list[dict]) -> list[str]:
    """Each exercise must be followed (before the next exercise) by a visible stub cell
    (raise NotImplementedError), a solution holding code that is hidden until opened,
    and a visible check cell (check_...). Returns what is missing, per exercise."""
    problems, current = [], None
    found: dict[str, set] = {}
    for b in blocks:
        if b["kind"] == "exercise":
            current = b["id"] or f"exercise {len(found) + 1}"
            found[current] = set()
        elif current is None or b["inSolution"]:
            continue
        elif b["kind"] == "solution":
            if b["solutionCode"].strip():
                found[current].add("solution")
            if b["solutionShown"]:
                problems.append(f"{current}: its solution code is shown before the reader opens it")
        elif "raise NotImplementedError" in b["source"]:
            found[current].add("stub")
        elif "check_" in b["source"]:
            found[current].add("check")
    for ex, parts in found.items():
        for part in ("stub", "solution", "check"):
            if part not in parts:
                problems.append(f"{ex}: no {part}")
    return problems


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

    outputs = page.locator(".cell_output").all_text_contents()
    bars = tqdm_lines(outputs)
    assert not bars, f"{page_file}: progress-bar lines in cell outputs: {bars[:3]}"

    source = (ROOT / f"{page_file}.md").read_text()
    blocks = page.evaluate(_EXERCISE_BLOCKS_JS)
    n_exercises = sum(b["kind"] == "exercise" for b in blocks)
    assert n_exercises == source.count("```{exercise}"), \
        f"{page_file}: {source.count('```{exercise}')} exercises in the source, {n_exercises} on the page"
    problems = exercise_problems(blocks)
    assert not problems, f"{page_file}: " + "; ".join(problems)

    broken = page.evaluate(
        "() => Array.from(document.images).filter(i => !(i.complete && i.naturalWidth > 0)).map(i => i.src)")
    assert not broken, f"{page_file}: images that did not load: {broken}"
    n_figures = page.locator(".cell_output img").count()
    if "plots." in source:
        assert n_figures > 0, f"{page_file} draws figures but none is on the page"

    page.screenshot(path=str(SHOTS / f"{Path(page_file).name}.png"), full_page=True)
    page.close()
    assert not outside, f"{page_file} tried to reach the network: {outside}"
    assert not failed, f"{page_file}: requests that failed: {failed}"


def test_tqdm_lines_are_recognised():
    bars = ["train:  45%|####5     | 45/100 [00:01<00:01, 40.0it/s]",
            "100%|##########| 30/30 [00:03<00:00,  9.87it/s]", "  3%|3 | 3/100 [00:30<16:10, 10.0s/it]"]
    plain = ["expert: 251.3 +/- 20.1 (spread) over 100 episodes", "landed 97 | crashed 2 | hovered 1",
             "off the road by t=200: BC 92%, DAgger 0%, expert 0%"]
    assert tqdm_lines(bars) == bars
    assert tqdm_lines(plain) == []


def test_exercise_problems_names_what_is_missing():
    def cell(source, in_solution=False):
        return {"kind": "cell", "id": "", "inSolution": in_solution, "source": source,
                "solutionCode": "", "solutionShown": False}

    def solution(code="def f(): return 1", shown=False):
        return {"kind": "solution", "id": "s", "inSolution": False, "source": "",
                "solutionCode": code, "solutionShown": shown}

    def exercise(name):
        return {"kind": "exercise", "id": name, "inSolution": False, "source": "",
                "solutionCode": "", "solutionShown": False}

    good = [exercise("a"), cell("def f():\n    raise NotImplementedError"), solution(),
            cell("def f(): return 1", in_solution=True), cell("check_f(f)")]
    assert exercise_problems(good) == []
    assert exercise_problems(good[:4]) == ["a: no check"]
    assert exercise_problems([good[0], *good[2:]]) == ["a: no stub"]
    assert exercise_problems([*good[:2], good[4]]) == ["a: no solution"]
    shown = [good[0], good[1], solution(shown=True), good[4]]
    assert exercise_problems(shown) == ["a: its solution code is shown before the reader opens it"]
    # the second exercise's parts do not count for the first
    assert exercise_problems([exercise("a"), exercise("b"), *good[1:]]) == [
        "a: no stub", "a: no solution", "a: no check"]
