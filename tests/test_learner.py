"""The learner's path: the student edition keeps a student's work, and `python -m lunarlab check` grades it."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys

import nbformat
import pytest

from lunarlab import book, grading
from lunarlab.book import ROOT


def _make(folder, *args):
    """Run a target of the course's Makefile in ``folder`` (a scratch checkout: its own student/ and
    _build/), with this checkout's venv, never reinstalling it."""
    venv = ROOT / ".venv"
    cmd = ["make", "--no-print-directory", "-C", str(folder), "-f", str(ROOT / "Makefile"),
           f"VENV={venv}", "-o", f"{venv}/bin/.installed", *args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=300, check=True)


def _edit(path, marker="# my own work\n"):
    nb = nbformat.read(path, as_version=4)
    cell = next(c for c in nb.cells if c.cell_type == "code" and "NotImplementedError" in c.source)
    cell.source = marker + cell.source
    nbformat.write(nb, path)
    return path.read_bytes()


# ------------------------------------------------------------ a student's work is never lost

def test_rewriting_refreshes_unchanged_notebooks_and_keeps_changed_ones(tmp_path):
    first = {w.path.name: w.status for w in book.write_edition(tmp_path, student=True)}
    assert set(first.values()) == {"new"} and len(first) == len(book.chapters())
    mine = _edit(tmp_path / "01-mdp.ipynb")
    # a notebook as last written is refreshed when its chapter changes
    stale = tmp_path / "02-toy-road.ipynb"
    manifest = json.loads((tmp_path / book.MANIFEST).read_text())
    old = stale.read_bytes().replace(b"toy road", b"old road")
    stale.write_bytes(old)
    manifest[stale.name] = book._digest(old)
    (tmp_path / book.MANIFEST).write_text(json.dumps(manifest))

    report = {w.path.name: w for w in book.write_edition(tmp_path, student=True)}
    assert report["01-mdp.ipynb"].status == "kept"
    assert (tmp_path / "01-mdp.ipynb").read_bytes() == mine
    assert report["02-toy-road.ipynb"].status == "refreshed" and b"old road" not in stale.read_bytes()
    assert {w.status for n, w in report.items() if n not in ("01-mdp.ipynb", "02-toy-road.ipynb")} == {"unchanged"}
    text = book.describe(list(report.values()), "student")
    assert "kept      " in text and "--force" in text and "01-mdp.ipynb" in text

    # still kept on the next run (the manifest keeps vouching only for what was written)
    assert {w.path.name: w.status for w in book.write_edition(tmp_path, student=True)}["01-mdp.ipynb"] == "kept"

    forced = {w.path.name: w for w in book.write_edition(tmp_path, student=True, force=True)}
    w = forced["01-mdp.ipynb"]
    assert w.status == "replaced" and w.backup.parent == tmp_path / book.BACKUPS
    assert w.backup.read_bytes() == mine and b"my own work" not in w.path.read_bytes()
    assert {x.status for n, x in forced.items() if n != "01-mdp.ipynb"} == {"unchanged"}


def test_a_notebook_the_manifest_does_not_know_is_kept(tmp_path):
    """No manifest (or a damaged one) vouches for nothing: a differing notebook is the student's."""
    book.write_edition(tmp_path, student=True)
    mine = _edit(tmp_path / "02-toy-road.ipynb")
    (tmp_path / book.MANIFEST).write_text("{not json")
    report = {w.path.name: w.status for w in book.write_edition(tmp_path, student=True)}
    assert report["02-toy-road.ipynb"] == "kept" and (tmp_path / "02-toy-road.ipynb").read_bytes() == mine
    (tmp_path / book.MANIFEST).unlink()
    report = {w.path.name: w.status for w in book.write_edition(tmp_path, student=True)}
    assert report["02-toy-road.ipynb"] == "kept" and report["01-mdp.ipynb"] == "unchanged"


def test_the_student_edition_lives_outside_build_and_out_of_git():
    assert book.STUDENT_DIR == ROOT / "student"
    assert not book.STUDENT_DIR.is_relative_to(ROOT / "_build")
    ignored = subprocess.run(["git", "check-ignore", "-q", "student/01-mdp.ipynb"], cwd=ROOT)
    assert ignored.returncode == 0, "student/ must be ignored by git"


def test_an_edited_notebook_survives_make_clean_and_a_second_make_student(tmp_path):
    """Through the Makefile, as a student would: make student, edit, make clean, make student."""
    student = tmp_path / "student"
    out = _make(tmp_path, "student").stdout
    assert "new" in out and (student / "01-mdp.ipynb").exists()
    mine = _edit(student / "01-mdp.ipynb")

    (tmp_path / "_build" / "html").mkdir(parents=True)
    _make(tmp_path, "clean")
    assert not (tmp_path / "_build").exists(), "make clean did not remove _build"
    assert (student / "01-mdp.ipynb").read_bytes() == mine

    out = _make(tmp_path, "student").stdout
    assert (student / "01-mdp.ipynb").read_bytes() == mine
    assert "kept" in out and "--force" in out and "FORCE=1" in out

    out = _make(tmp_path, "student", "FORCE=1").stdout
    assert "replaced" in out
    backups = list((student / book.BACKUPS).glob("01-mdp-*.ipynb"))
    assert len(backups) == 1 and backups[0].read_bytes() == mine
    assert b"my own work" not in (student / "01-mdp.ipynb").read_bytes()


# ------------------------------------------------------------ grading from a shell

def _cells_of_exercise(nb, label):
    """The cells from an exercise's directive up to and including its check cell."""
    exercise = next(e for e in grading.find_exercises(nb) if e.label == label)
    start = next(i for i, c in enumerate(nb.cells) if c.cell_type == "markdown" and label in c.source)
    return nb.cells[start:exercise.check_cell + 1]


def _set_function(cells, name, source):
    stub = next(c for c in cells if c.cell_type == "code" and f"def {name}(" in c.source)
    assert "NotImplementedError" in stub.source
    stub.source = source


@pytest.fixture(scope="module")
def three_verdicts(tmp_path_factory):
    """Chapter 1's student edition: its exercise solved, chapter 2's appended and answered wrongly
    (the learner's own moves kept as labels, a known mistake), chapter 4's appended and left untouched."""
    folder = tmp_path_factory.mktemp("learner")
    book.write_edition(folder, student=True)
    nb = nbformat.read(folder / "01-mdp.ipynb", as_version=4)
    _solve(nb, "01-mdp")

    road = _cells_of_exercise(nbformat.read(folder / "02-toy-road.ipynb", as_version=4), "ex-dagger-aggregate")
    _set_function(road, "aggregate_disagreements",
                  "def aggregate_disagreements(S_agg, a_agg, S_new, a_learner, expert_label, tol):\n"
                  "    wrong = np.abs(a_learner - expert_label(S_new)) > tol\n"
                  "    return np.vstack([S_agg, S_new[wrong]]), np.concatenate([a_agg, a_learner[wrong]])\n")
    cloning = _cells_of_exercise(nbformat.read(folder / "04-behavioral-cloning.ipynb", as_version=4),
                                 "ex-cloning-loss")
    nb.cells += road + cloning
    path = folder / "mine" / "01-mdp.ipynb"
    path.parent.mkdir()
    nbformat.write(nb, path)
    return path


def _check(path, *args):
    return subprocess.run([sys.executable, "-m", "lunarlab", "check", str(path), *args], capture_output=True,
                          text=True, timeout=900, env={**os.environ, "OMP_NUM_THREADS": "1"})


def test_check_grades_right_wrong_and_untouched(three_verdicts):
    before = three_verdicts.read_bytes()
    run = _check(three_verdicts)
    assert run.returncode == 1, run.stdout + run.stderr
    verdict = dict((label, v) for v, label in
                   re.findall(r"^  (correct|wrong|not attempted) +.* \[([\w-]+)\]$", run.stdout, re.M))
    graded = grading.find_exercises(nbformat.read(three_verdicts, as_version=4))
    assert set(verdict) == {e.label for e in graded}, run.stdout
    assert verdict.pop("ex-dagger-aggregate") == "wrong" and verdict.pop("ex-cloning-loss") == "not attempted"
    assert "ex-discounted-return" in verdict and set(verdict.values()) == {"correct"}, run.stdout  # chapter 1's
    wrong = run.stdout.split("ex-dagger-aggregate]")[1].split("[ex-cloning-loss]")[0]
    for word in ("input:", "expected:", "actual:"):
        assert word in wrong, run.stdout
    assert f"{len(verdict)} correct, 1 wrong, 1 not attempted" in run.stdout
    assert "cells outside the checks" not in run.stdout, run.stdout
    assert three_verdicts.read_bytes() == before, "grading must not change the student's file"


def _solve(nb, chapter):
    """Replace every stub of ``nb`` with the reference solution of the same function in ``chapter``."""
    full = book.chapter_notebook(ROOT / "book" / f"{chapter}.md")
    for cell in nb.cells:
        name = re.search(r"^def (\w+)\(", cell.source, re.M)
        if cell.cell_type == "code" and name and "NotImplementedError" in cell.source:
            cell.source = next(c.source for c in full.cells if c.cell_type == "code" and "NotImplementedError"
                               not in c.source and f"def {name.group(1)}(" in c.source)
    return nb


def test_check_exits_0_when_nothing_is_wrong(tmp_path):
    """Chapter 1's student edition with every stub replaced by its reference: all correct, exit 0."""
    book.write_edition(tmp_path, student=True)
    path = tmp_path / "01-mdp.ipynb"
    nbformat.write(_solve(nbformat.read(path, as_version=4), "01-mdp"), path)
    run = _check(path)
    assert run.returncode == 0, run.stdout + run.stderr
    n = len(grading.find_exercises(nbformat.read(path, as_version=4)))
    assert n >= 1 and f"{n} correct, 0 wrong, 0 not attempted" in run.stdout, run.stdout
    assert "correct        The discounted return [ex-discounted-return]" in run.stdout


def test_check_refuses_a_missing_file(tmp_path):
    run = _check(tmp_path / "nowhere.ipynb")
    assert run.returncode == 2 and "no such file" in run.stderr and not run.stdout


def test_check_refuses_what_is_not_a_course_chapter(tmp_path, capsys):
    from lunarlab.__main__ import main

    other = nbformat.v4.new_notebook(cells=[nbformat.v4.new_code_cell("print('hello')")])
    nbformat.write(other, tmp_path / "homework.ipynb")
    (tmp_path / "notes.txt").write_text("hello")
    (tmp_path / "broken.ipynb").write_text("{not json")
    for name, says in [("homework.ipynb", "not a course chapter"), ("notes.txt", "not a notebook"),
                       ("broken.ipynb", "cannot be read")]:
        assert main(["check", str(tmp_path / name)]) == 2, name
        out, err = capsys.readouterr()
        assert says in err and not out, (name, err)
    # a chapter with no exercises is a chapter, with nothing to grade
    book.write_edition(tmp_path, student=True)
    assert main(["check", str(tmp_path / "intro.ipynb")]) == 0
    assert "nothing to grade" in capsys.readouterr().out


def test_verdicts_from_check_cell_outputs():
    """The three verdicts come from what exercises.py's checks print or raise."""
    from lunarlab.exercises import ExerciseFailed, check_discounted_return

    def cell(*outputs):
        return nbformat.from_dict({"cell_type": "code", "source": "", "metadata": {}, "outputs": list(outputs)})

    def result(verdict):
        return {"output_type": "execute_result", "data": {"text/plain": repr(verdict)}, "metadata": {}}

    def stub(rewards, gamma):
        raise NotImplementedError

    assert grading.verdict_of(cell(result(check_discounted_return(stub))))[0] == grading.NOT_ATTEMPTED
    assert grading.verdict_of(cell(result(check_discounted_return(lambda r, g: sum(g ** t * x for t, x in
                                                                                   enumerate(r))))))[0] == "correct"
    with pytest.raises(ExerciseFailed) as failed:
        check_discounted_return(lambda r, g: sum(r))
    error = {"output_type": "error", "ename": "ExerciseFailed", "evalue": str(failed.value), "traceback": []}
    verdict, detail = grading.verdict_of(cell(error))
    assert verdict == grading.WRONG and detail.startswith("input:") and "expected:" in detail and "actual:" in detail
    typo = {"output_type": "error", "ename": "TypeError", "evalue": "unsupported operand", "traceback": []}
    assert grading.verdict_of(cell(typo)) == (grading.WRONG, "your code raised an error inside the check: "
                                                             "TypeError: unsupported operand")
    assert grading.verdict_of(cell())[0] == grading.WRONG  # a check cell that printed nothing gives no pass


def test_a_check_that_never_ran_is_no_pass(tmp_path):
    """A timeout stops the run: the checks after it get a verdict that says so, not a pass (nor a saved one)."""
    book.write_edition(tmp_path, student=True)
    path = tmp_path / "01-mdp.ipynb"
    nb = nbformat.read(path, as_version=4)
    nb.cells.insert(1, nbformat.v4.new_code_cell("import time\ntime.sleep(60)"))
    for e in grading.find_exercises(nb):  # outputs saved from an earlier run, claiming a pass
        nb.cells[e.check_cell].outputs = [nbformat.v4.new_output(
            "execute_result", {"text/plain": "[x] correct: all checks passed."}, execution_count=1)]
    nbformat.write(nb, path)
    result = grading.grade(path, timeout=3)
    assert result.exercises and all(e.verdict == grading.WRONG and "not run" in e.detail for e in result.exercises)
    assert not result.passed
