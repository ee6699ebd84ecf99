"""The book's structure and its student edition."""

import json
import re
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import nbformat
import pytest

from lunarlab import book

ROOT = book.ROOT


def test_every_chapter_is_in_the_toc_and_every_toc_entry_exists():
    executable = {p.resolve() for p in (ROOT / "book").glob("*.md") if book.is_notebook(p)}
    listed = {p.resolve() for p in book.chapters()}
    missing = sorted(str(p.relative_to(ROOT)) for p in executable - listed)
    assert not missing, f"executable chapters missing from _toc.yml (nbval would skip them): {missing}"
    for entry in book.toc_files():
        assert (ROOT / f"{entry}.md").exists(), f"_toc.yml lists {entry} but the file does not exist"
    assert len(listed) >= 4


def _solution_code(text):
    """The code cells inside gated solution blocks, as source strings."""
    blocks = re.findall(r"\{solution-start\}.*?\{solution-end\}", text, re.S)
    return [c.strip() for b in blocks for c in re.findall(r"```\{code-cell\}[^\n]*\n(.*?)```", b, re.S)]


def test_exercise_chapters_have_stub_solution_and_check():
    with_exercises = [p for p in book.chapters() if "{exercise}" in p.read_text()]
    assert len(with_exercises) >= 2
    for path in with_exercises:
        text = path.read_text()
        assert _solution_code(text), f"{path.name}: an exercise without a gated solution"
        assert "raise NotImplementedError" in text and "check_" in text, path.name


@pytest.fixture(scope="module")
def student_edition(tmp_path_factory):
    out = tmp_path_factory.mktemp("student")
    return {p.stem: p for p in book.write_notebooks(out, student=True)}


def test_student_edition_has_no_solution_code(student_edition):
    assert set(student_edition) == {p.stem for p in book.chapters()}
    for path in book.chapters():
        nb = nbformat.read(student_edition[path.stem], as_version=4)
        sources = "\n".join(c.source for c in nb.cells)
        assert "solution-start" not in sources and "solution-end" not in sources, path.name
        for code in _solution_code(path.read_text()):
            body = "\n".join(code.splitlines()[1:])  # the def line is the stub's too
            assert body.strip() and body not in sources, f"{path.name}: solution code leaked"


def test_strip_solutions_removes_only_the_gated_block():
    text = ("intro\n\n````{solution-start} ex\n:class: dropdown\n````\n\nsecret\n\n```{code-cell} ipython3\n"
            "x = 42\n```\n\n````{solution-end}\n````\n\noutro\n")
    assert book.strip_solutions(text) == "intro\n\n\noutro\n"


def _graded(path):
    """``python -m lunarlab check PATH``, as a student runs it."""
    return subprocess.run([sys.executable, "-m", "lunarlab", "check", str(path)],
                          capture_output=True, text=True, timeout=3 * 3600)


def test_student_edition_runs_to_the_end_and_reports_unattempted(student_edition):
    """Every chapter with exercises, as the student gets it, graded untouched: each exercise
    is reported not attempted, none wrong, and every other cell runs. Two chapters run at a
    time; a model both need is trained once (the cache's lock), so a fresh clone trains here."""
    chapters = [p for p in book.chapters() if "{exercise}" in p.read_text()]
    with ThreadPoolExecutor(2) as pool:
        runs = list(pool.map(_graded, [student_edition[p.stem] for p in chapters]))
    for path, run in zip(chapters, runs):
        exercises = len(re.findall(r"^`{3,}\{exercise\}", path.read_text(), re.M))
        assert run.returncode == 0, f"{path.name}: {run.stdout}{run.stderr[-3000:]}"
        assert run.stdout.rstrip().endswith(f"0 correct, 0 wrong, {exercises} not attempted"), \
            f"{path.name}: {run.stdout}"


def test_full_edition_notebooks_are_valid_and_complete(tmp_path):
    written = book.write_notebooks(tmp_path)
    assert [p.stem for p in written] == [p.stem for p in book.chapters()]
    for path in written:
        nb = nbformat.read(path, as_version=4)
        nbformat.validate(nb)
        assert nb.metadata.kernelspec.name == "python3"
        source = (ROOT / "book" / f"{path.stem}.md").read_text()
        assert source.count("```{code-cell}") == sum(c.cell_type == "code" for c in nb.cells)


_TINY_CHAPTER = """---
jupytext:
  text_representation:
    extension: .md
    format_name: myst
kernelspec:
  display_name: Python 3
  language: python
  name: python3
---

# Chapter {n}

```{{code-cell}} ipython3
import json, time
from pathlib import Path
running = Path({running!r})
mine, met = running / "c{n}", running.parent / "met"
mine.touch()
deadline = time.time() + 15
while (not (others := sorted(p.name for p in running.iterdir() if p != mine)) and not met.exists()
       and time.time() < deadline):
    time.sleep(0.1)      # wait (at most 15 s) until another chapter is running too, or two have met
if others:
    met.touch()
{extra}
mine.unlink()
with open({log!r}, "a") as f:
    f.write(json.dumps({{"chapter": {n}, "beside": others}}) + "\\n")
```
"""


def _tiny_book(root: Path, chapters: int, extra: dict[int, str] | None = None) -> Path:
    """A book of ``chapters`` executable chapters. Each waits until another one is running (at
    most 15 s, and no longer once two have met) and logs which ones it saw running beside it."""
    log, running = root / "ran.jsonl", root / "running"
    running.mkdir()
    (root / "_config.yml").write_text(
        "title: tiny\nonly_build_toc_files: true\nexclude_patterns: ['_build', 'ran.jsonl', 'running', 'met']\n"
        "execute:\n  execute_notebooks: force\n  timeout: 60\n"
        "latex:\n  use_jupyterbook_latex: false\n"
        "sphinx:\n  extra_extensions:\n    - lunarlab.book\n")
    (root / "index.md").write_text("# Tiny\n")
    (root / "_toc.yml").write_text("format: jb-book\nroot: index\nchapters:\n"
                                   + "".join(f"  - file: c{n}\n" for n in range(chapters)))
    for n in range(chapters):
        (root / f"c{n}.md").write_text(_TINY_CHAPTER.format(n=n, log=str(log), running=str(running),
                                                            extra=(extra or {}).get(n, "")))
    return log


def test_html_build_executes_chapters_side_by_side(tmp_path):
    log = _tiny_book(tmp_path, chapters=6)
    assert book.build_html(jobs=3, root=tmp_path)
    runs = [json.loads(line) for line in log.read_text().splitlines()]
    assert sorted(r["chapter"] for r in runs) == list(range(6))     # each chapter executed once
    assert (tmp_path / "_build" / "html" / "c5.html").exists()
    assert any(r["beside"] for r in runs), f"no chapter ran while another one did: {runs}"


def test_html_build_fails_when_a_chapter_fails_in_a_parallel_reader(tmp_path):
    _tiny_book(tmp_path, chapters=6, extra={4: "raise RuntimeError('chapter 4 is broken')"})
    assert not book.build_html(jobs=3, root=tmp_path)


def test_html_build_needs_at_least_one_job():
    with pytest.raises(ValueError, match="at least 1"):
        book.build_html(jobs=0)
