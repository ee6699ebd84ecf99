"""Grade a student's notebook from a shell: ``python -m lunarlab check NOTEBOOK``.

The notebook runs top to bottom in a fresh ``python3`` kernel whose working
folder is the notebook's own (as when the learner runs it in JupyterLab); the
file itself is not modified. A cell that fails does not stop the run, so every
exercise gets a verdict. Each exercise of a chapter is a ``{exercise}``
directive followed by a stub and a check cell that calls a ``check_*``
function of :mod:`lunarlab.exercises`; the verdict is read from what that
check cell produced:

* correct: the check returned a true :class:`~lunarlab.exercises.Verdict`;
* not attempted: the check returned a false one (the stub still raises
  ``NotImplementedError``);
* wrong: the check raised :class:`~lunarlab.exercises.ExerciseFailed` (its
  message names the input, the expected and the actual value), or the
  student's code raised some other error inside the check, or the check cell
  gave no verdict at all.

A file that does not exist, is not a notebook, or is not a course chapter
raises :class:`NotAChapter`.
"""

from __future__ import annotations

import dataclasses
import os
import re
import textwrap
from pathlib import Path

from .book import ROOT, chapters

CORRECT, WRONG, NOT_ATTEMPTED = "correct", "wrong", "not attempted"

EXERCISE = re.compile(r"^(`{3,}|:{3,})\{exercise(?:-start)?\}[ \t]*(?P<title>[^\n]*)\n(?P<options>(?::[^\n]*\n)*)", re.M)
LABEL = re.compile(r"^:label:[ \t]*(\S+)", re.M)
CHECK_CALL = re.compile(r"(?<![\w.])(check_\w+)\s*\(")  # a call, e.g. `check_x(f)` or `verdict = check_x(f)`
ANSI = re.compile(r"\x1b\[[0-9;]*m")


class NotAChapter(ValueError):
    """The file cannot be graded: missing, unreadable, or not one of the course's chapters."""


@dataclasses.dataclass
class Exercise:
    """One exercise of a notebook and, once graded, its verdict."""

    title: str
    label: str
    check_cell: int | None = None  # index of the check cell in the notebook
    verdict: str | None = None
    detail: str = ""


@dataclasses.dataclass
class Grade:
    """The verdicts of one notebook, plus errors raised by cells outside the checks."""

    path: Path
    chapter: str
    exercises: list[Exercise]
    other_errors: list[str]

    def count(self, verdict: str) -> int:
        return sum(e.verdict == verdict for e in self.exercises)

    @property
    def passed(self) -> bool:
        """No exercise is wrong and every other cell ran (not attempted ones do not fail the notebook)."""
        return self.count(WRONG) == 0 and not self.other_errors

    def report(self) -> str:
        lines = [f"{self.path} (chapter {self.chapter}): {len(self.exercises)} exercise(s)"]
        for e in self.exercises:
            lines.append(f"  {e.verdict:<14} {e.title} [{e.label}]")
            lines.extend(f"      {line}" for line in e.detail.splitlines())
        if self.other_errors:
            lines.append("  cells outside the checks raised errors (later cells may depend on them):")
            lines.extend(f"      {line}" for line in self.other_errors)
        lines.append(f"{self.count(CORRECT)} correct, {self.count(WRONG)} wrong, "
                     f"{self.count(NOT_ATTEMPTED)} not attempted")
        return "\n".join(lines)


def load_chapter(path: Path):
    """Read ``path`` (an .ipynb, or a chapter's .md) and return ``(notebook, chapter name)``.

    A course chapter is a notebook written by ``make student``/``make notebooks``
    (its metadata names the chapter) or a file named after a chapter of the book.
    """
    import nbformat

    path = Path(path)
    if not path.is_file():
        raise NotAChapter(f"{path}: no such file")
    known = {p.stem for p in chapters(ROOT)}
    try:
        if path.suffix == ".md":
            import jupytext

            nb = jupytext.read(path, fmt="md:myst")
        elif path.suffix == ".ipynb":
            nb = nbformat.read(path, as_version=4)
        else:
            raise NotAChapter(f"{path}: not a notebook (expected an .ipynb, or a chapter's .md)")
    except NotAChapter:
        raise
    except Exception as exc:  # nbformat/json raise many kinds of errors on a damaged file
        raise NotAChapter(f"{path}: cannot be read as a notebook ({type(exc).__name__}: {exc})") from exc
    chapter = (nb.metadata.get("lunarlab") or {}).get("chapter")
    if chapter is None and path.stem in known:
        chapter = path.stem
    if chapter not in known:
        names = ", ".join(sorted(known))
        raise NotAChapter(f"{path}: not a course chapter (its metadata names none, and its name is not one of: "
                          f"{names}). Grade a notebook written by `make student`, e.g. student/01-mdp.ipynb.")
    return nb, chapter


def find_exercises(nb) -> list[Exercise]:
    """Each ``{exercise}`` directive and the first check cell (a ``check_*(...)`` call) after it."""
    exercises: list[Exercise] = []
    for i, cell in enumerate(nb.cells):
        if cell.cell_type == "markdown":
            for m in EXERCISE.finditer(cell.source):
                label = LABEL.search(m.group("options"))
                exercises.append(Exercise(m.group("title").strip() or "exercise",
                                          label.group(1) if label else f"exercise {len(exercises) + 1}"))
        elif cell.cell_type == "code" and exercises and exercises[-1].check_cell is None:
            if CHECK_CALL.search(cell.source):
                exercises[-1].check_cell = i
    return exercises


def _text(output) -> str:
    if output.output_type == "stream":
        return output.text
    if output.output_type in ("execute_result", "display_data"):
        return output.get("data", {}).get("text/plain", "")
    return ""


def _error(output) -> str:
    return ANSI.sub("", f"{output.ename}: {output.evalue}")


def verdict_of(cell) -> tuple[str, str]:
    """The verdict an executed check cell produced, and its detail."""
    errors = [o for o in cell.get("outputs", []) if o.output_type == "error"]
    if errors:
        err = errors[0]
        if err.ename == "ExerciseFailed":
            lines = ANSI.sub("", err.evalue).splitlines() or [""]
            return WRONG, textwrap.dedent("\n".join(lines[1:])).strip() or lines[0]
        if err.ename == "NotRun":
            return WRONG, err.evalue
        return WRONG, f"your code raised an error inside the check: {_error(err)}"
    text = ANSI.sub("", "".join(_text(o) for o in cell.get("outputs", [])))
    if "not attempted yet" in text:
        return NOT_ATTEMPTED, ""
    if "correct: all checks passed" in text:
        return CORRECT, ""
    return WRONG, "the check cell gave no verdict (was it changed?)"


def grade(path: Path, timeout: int = 1800) -> Grade:
    """Run the notebook at ``path`` from its folder and grade each exercise."""
    import nbformat
    from nbclient import NotebookClient
    from nbclient.exceptions import CellTimeoutError, DeadKernelError

    from . import kernels

    path = Path(path).resolve()
    nb, chapter = load_chapter(path)
    exercises = find_exercises(nb)
    if exercises:
        for cell in nb.cells:  # outputs saved with the file are not this run's: a stale pass must not count
            if cell.cell_type == "code":
                cell.outputs, cell.execution_count = [], None
        os.environ.setdefault("LUNARLAB_PROGRESS", "0")  # no progress bars in outputs nobody reads
        kernels.use_ipc()  # graded side by side (the tests do): no TCP port race between kernels
        client = NotebookClient(nb, timeout=timeout, kernel_name="python3", allow_errors=True,
                                resources={"metadata": {"path": str(path.parent)}})
        try:
            client.execute()
        except (CellTimeoutError, DeadKernelError) as exc:  # the rest did not run: no verdict for it
            for e in exercises:
                if e.check_cell is not None and not nb.cells[e.check_cell].get("outputs"):
                    reason = f"not run: {type(exc).__name__}: {exc}".splitlines()[0]
                    nb.cells[e.check_cell].outputs = [nbformat.from_dict(
                        {"output_type": "error", "ename": "NotRun", "evalue": reason, "traceback": []})]
    checks = set()
    for e in exercises:
        if e.check_cell is None:
            e.verdict, e.detail = WRONG, "no check cell follows this exercise (was it deleted?)"
        else:
            checks.add(e.check_cell)
            e.verdict, e.detail = verdict_of(nb.cells[e.check_cell])
    other = []
    for i, cell in enumerate(nb.cells):
        if cell.cell_type != "code" or i in checks or "raises-exception" in cell.get("metadata", {}).get("tags", []):
            continue
        for o in cell.get("outputs", []):
            if o.output_type == "error":
                other.append(f"cell {i + 1}: {_error(o).splitlines()[0]}")
    return Grade(path, chapter, exercises, other)
