"""The learner's lab, tested as a learner would use it.

* ``make lab`` (in a scratch folder, with this checkout's venv) writes the
  student edition and starts JupyterLab on it, headless on a free local port
  with a token; the test checks that it serves the lab and the notebooks with
  the venv's kernel, then stops it.
* One chapter of the student edition runs with nbclient from its own folder,
  as the lab's kernel would run it, and finds the checkout's model cache.
* In headless Chromium the lab opens a chapter with the course's kernel; the
  screenshot goes to ``_build/screenshots/lab.png``. Without Chromium this one
  is skipped, except in CI (``CI=true``), as in tests/test_browser.py.
"""

from __future__ import annotations

import os
import secrets
import shutil
import signal
import socket
import subprocess
import time
import urllib.error
import urllib.request
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

from lunarlab import artifacts, book
from lunarlab.book import ROOT

SHOTS = ROOT / "_build" / "screenshots"
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
FLAGS = ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync"]
VENV = ROOT / ".venv"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _get(url: str, timeout: float = 10):
    """(status, body) of a GET, without following redirects."""
    class NoRedirect(urllib.request.HTTPRedirectHandler):
        def redirect_request(self, *args, **kwargs):
            return None

    try:
        with urllib.request.build_opener(NoRedirect).open(url, timeout=timeout) as r:
            return r.status, r.read()
    except urllib.error.HTTPError as e:
        return e.code, b""


@pytest.fixture(scope="module")
def lab(tmp_path_factory):
    """``make lab`` in a scratch folder, headless on a free port; stopped at the end."""
    folder = tmp_path_factory.mktemp("checkout")
    port, token = _free_port(), secrets.token_hex(16)
    args = (f"--no-browser --ServerApp.ip=127.0.0.1 --ServerApp.port={port} --ServerApp.port_retries=0 "
            f"--IdentityProvider.token={token}")
    log = open(folder / "lab.log", "w")
    proc = subprocess.Popen(["make", "--no-print-directory", "-C", str(folder), "-f", str(ROOT / "Makefile"),
                             f"VENV={VENV}", "-o", f"{VENV}/bin/.installed", "lab", f"LAB_ARGS={args}"],
                            stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    base = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + 180
        while True:
            if proc.poll() is not None:
                pytest.fail(f"make lab exited with {proc.returncode}:\n{(folder / 'lab.log').read_text()}")
            try:
                if _get(f"{base}/api/status?token={token}", timeout=2)[0] == 200:
                    break
            except OSError:
                pass
            if time.monotonic() > deadline:
                pytest.fail(f"JupyterLab did not answer in 180 s:\n{(folder / 'lab.log').read_text()}")
            time.sleep(1)
        yield {"url": base, "token": token, "folder": folder, "proc": proc}
    finally:
        _stop(proc)
        log.close()


def _stop(proc):
    """Stop make and the lab it started (its own process group)."""
    for sig, wait in ((signal.SIGTERM, 30), (signal.SIGKILL, 10)):
        try:
            os.killpg(proc.pid, sig)
        except ProcessLookupError:
            return
        try:
            proc.wait(timeout=wait)
            return
        except subprocess.TimeoutExpired:
            pass


def test_make_lab_serves_the_student_edition_with_the_venv_kernel(lab):
    import json

    base, token = lab["url"], lab["token"]
    status, page = _get(f"{base}/lab?token={token}")
    assert status == 200 and b"JupyterLab" in page
    assert _get(f"{base}/api/contents")[0] == 403, "the lab must not serve without its token"

    status, body = _get(f"{base}/api/contents?token={token}")
    names = {item["name"] for item in json.loads(body)["content"]}
    assert status == 200 and {f"{p.stem}.ipynb" for p in book.chapters()} <= names, names
    assert (lab["folder"] / "student" / book.MANIFEST).exists()
    nb = nbformat.read(lab["folder"] / "student" / "01-mdp.ipynb", as_version=4)
    assert nb.metadata["lunarlab"]["edition"] == "student"

    specs = json.loads(_get(f"{base}/api/kernelspecs?token={token}")[1])
    assert specs["default"] == "python3" == nb.metadata.kernelspec.name
    argv = specs["kernelspecs"]["python3"]["spec"]["argv"]
    assert Path(argv[0]).parent == VENV / "bin", argv  # the course's venv, where lunarlab is installed


def test_student_chapter_runs_from_its_folder(tmp_path):
    """Chapter 1 of the student edition, run by a python3 kernel started in the student's folder."""
    book.write_edition(tmp_path, student=True)
    path = tmp_path / "01-mdp.ipynb"
    nb = nbformat.read(path, as_version=4)
    nb.cells.append(nbformat.v4.new_code_cell(
        "import os\nfrom lunarlab.artifacts import cache_dir\nprint('cwd', os.getcwd())\nprint('cache', cache_dir())"))
    NotebookClient(nb, timeout=600, kernel_name="python3", resources={"metadata": {"path": str(tmp_path)}}).execute()
    texts = ["".join(o.get("text", "") + o.get("data", {}).get("text/plain", "") for o in c.get("outputs", []))
             for c in nb.cells if c.cell_type == "code"]
    assert any("not attempted yet" in t for t in texts), "the untouched exercise is not reported"
    assert f"cwd {tmp_path}" in texts[-1]
    assert f"cache {artifacts.cache_dir()}" in texts[-1], "a notebook outside book/ must find the same cache"


def test_the_cache_belongs_to_the_checkout_not_to_the_working_folder(monkeypatch, tmp_path):
    monkeypatch.delenv("LUNARLAB_CACHE", raising=False)
    monkeypatch.chdir(tmp_path)
    assert artifacts.cache_dir() == ROOT / ".cache" / "lunarlab"


def test_lab_page_in_chromium(lab):
    if CHROMIUM is None:
        reason = "lab screenshot skipped: no Chromium installed (apt-get install chromium)"
        if os.environ.get("CI"):
            pytest.fail("CI requires the lab screenshot, but " + reason, pytrace=False)
        pytest.skip(reason)
    from playwright.sync_api import Error as PlaywrightError, expect, sync_playwright

    SHOTS.mkdir(parents=True, exist_ok=True)
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=FLAGS)
        try:
            page = browser.new_page(viewport={"width": 1400, "height": 900})
            page.goto(f"{lab['url']}/lab/tree/01-mdp.ipynb?token={lab['token']}", timeout=120_000)
            page.wait_for_selector(".jp-NotebookPanel .jp-Cell", timeout=120_000)
            # the course's kernel starts without asking the learner to pick one, and goes idle
            kernel = page.locator(".jp-NotebookPanel-toolbar .jp-Toolbar-kernelName").first
            expect(kernel).to_contain_text("lunarlab", timeout=120_000)
            indicator = page.locator(".jp-NotebookPanel .jp-Notebook-ExecutionIndicator").first
            expect(indicator).to_have_attribute("data-status", "idle", timeout=120_000)
            assert page.locator(".jp-Dialog").count() == 0, page.locator(".jp-Dialog").first.inner_text()
            expect(page.locator(".jp-NotebookPanel .jp-MarkdownOutput h1").first).to_contain_text("The robot as a function")
            for button in page.get_by_role("button", name="No").all():  # the "Jupyter news?" toast
                try:
                    button.click(timeout=3000)
                except PlaywrightError:  # it went away by itself
                    pass
            # the first code cell imports lunarlab and shows the observation table
            page.locator(".jp-NotebookPanel .jp-CodeCell .cm-content").first.click()
            page.keyboard.press("Control+Enter")
            output = page.locator(".jp-NotebookPanel .jp-CodeCell .jp-OutputArea-output").first
            expect(output).to_contain_text("observation", timeout=120_000)
            expect(page.locator(".jp-NotebookPanel .jp-OutputArea-output[data-mime-type*='stderr']")).to_have_count(0)
            expect(indicator).to_have_attribute("data-status", "idle", timeout=120_000)
            output.scroll_into_view_if_needed()
            page.screenshot(path=str(SHOTS / "lab.png"))
        finally:
            browser.close()


def test_progress_is_a_widget_in_a_kernel_and_silent_when_turned_off(tmp_path):
    """With ipywidgets installed, lunarlab's bars draw as notebook widgets; LUNARLAB_PROGRESS=0 silences them."""
    source = ("import os\nos.environ['LUNARLAB_PROGRESS'] = '{flag}'\nfrom lunarlab.progress import progress_bar\n"
              "bar = progress_bar(range(3), desc='training')\nfor _ in bar:\n    pass")
    outputs = {}
    for flag in ("1", "0"):
        nb = nbformat.v4.new_notebook(cells=[nbformat.v4.new_code_cell(source.format(flag=flag))])
        NotebookClient(nb, timeout=120, kernel_name="python3", resources={"metadata": {"path": str(tmp_path)}}).execute()
        outputs[flag] = nb.cells[0].outputs
    widget = [o for o in outputs["1"] if "application/vnd.jupyter.widget-view+json" in o.get("data", {})]
    assert widget and "training" in widget[0]["data"]["text/plain"], outputs["1"]
    assert outputs["0"] == [], outputs["0"]  # nothing drawn, no text either
