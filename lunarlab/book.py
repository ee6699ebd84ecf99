"""Plumbing for the book itself: glued numbers, the chapter list, the editions.

* :func:`glue` puts a computed number into the prose (myst-nb's glue, with
  numpy scalars turned into plain Python numbers so that formats like ``:.1f``
  work).
* :func:`chapters` reads ``_toc.yml``: the executable chapters, in order.
* ``python -m lunarlab.book notebooks|student`` writes every chapter as an
  ``.ipynb``: the full edition (``_build/notebooks``), or the student edition
  with the solutions (gated ``solution-start`` ... ``solution-end`` blocks)
  removed (``student/`` at the top of the checkout, ignored by git and kept by
  ``make clean``).
* ``python -m lunarlab.book html --jobs N`` builds the HTML book (``make html``):
  ``jupyter-book build . -W --keep-going`` with N Sphinx reader processes, so
  that chapters execute side by side (:func:`build_html`). This module is also
  the Sphinx extension that lets Sphinx read in parallel (:func:`setup`).

Writing an edition again never overwrites a notebook its reader has changed.
Beside the notebooks, a manifest (:data:`MANIFEST`) keeps the hash of each
file as it was written; a notebook whose bytes no longer match it was changed
(edited, or run and saved) and is kept, with a message that says so. Only
``--force`` replaces it, after copying it to ``backups/NAME-TIMESTAMP.ipynb``.
Unchanged notebooks are refreshed from the chapters.
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import hashlib
import json
import re
import shutil
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parent.parent


class Words(str):
    """Text glued into the prose as it is (a plain str would show its quotes)."""

    def __repr__(self) -> str:
        return str(self)


def glue(name: str, value: Any) -> Any:
    """Glue ``value`` under ``name`` for ``{glue:text}`` in the prose; returns it.
    Text is glued without quotes."""
    from myst_nb import glue as _glue

    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, str) and not isinstance(value, Words):
        value = Words(value)
    _glue(name, value, display=False)
    return value


def toc_files(root: Path = ROOT) -> list[str]:
    """Every file listed in ``_toc.yml`` (root first), without extension."""
    import yaml

    toc = yaml.safe_load((root / "_toc.yml").read_text())
    files = [toc["root"]]

    def walk(node):
        if isinstance(node, dict):
            if "file" in node:
                files.append(node["file"])
            for value in node.values():
                walk(value)
        elif isinstance(node, list):
            for item in node:
                walk(item)

    walk({k: v for k, v in toc.items() if k != "root"})
    return files


def is_notebook(path: Path) -> bool:
    """A MyST markdown file with a kernelspec in its front matter is an executable chapter."""
    head = path.read_text()[:2000]
    return head.startswith("---") and "kernelspec:" in head.split("---", 2)[1]


def chapters(root: Path = ROOT) -> list[Path]:
    """The executable chapters listed in ``_toc.yml``, in reading order."""
    paths = [root / f"{f}.md" for f in toc_files(root)]
    return [p for p in paths if p.exists() and is_notebook(p)]


SOLUTION = re.compile(r"^(`{3,}|:{3,})\{solution-start\}.*?^(`{3,}|:{3,})\{solution-end\}[^\n]*\n\2[ \t]*\n?",
                      re.S | re.M)


def strip_solutions(text: str) -> str:
    """Remove every gated solution block (start marker, content, end marker)."""
    return SOLUTION.sub("", text)


MANIFEST = ".lunarlab-edition.json"
BACKUPS = "backups"
STUDENT_DIR = ROOT / "student"
NOTEBOOKS_DIR = ROOT / "_build" / "notebooks"


@dataclasses.dataclass(frozen=True)
class Written:
    """What writing one notebook of an edition did.

    ``status`` is one of ``"new"`` (it was not there), ``"refreshed"`` (it was
    there as last written, and is now rewritten from the chapter),
    ``"unchanged"`` (already identical), ``"kept"`` (its reader changed it, so
    it was left alone) or ``"replaced"`` (changed, but ``force``: ``backup``
    holds the reader's copy).
    """

    path: Path
    status: str
    backup: Path | None = None


def _digest(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def chapter_notebook(path: Path, student: bool = False):
    """One chapter as an nbformat notebook (solutions stripped for students), tagged with its chapter."""
    import jupytext

    text = path.read_text()
    if student:
        text = strip_solutions(text)
        if "{solution-start}" in text or "{solution-end}" in text:
            raise ValueError(f"{path.name}: a solution block is not closed properly")
    nb = jupytext.reads(text, fmt="md:myst")
    nb.metadata["lunarlab"] = {"chapter": path.stem, "edition": "student" if student else "full"}
    for i, cell in enumerate(nb.cells):
        cell.id = f"{path.stem}-{i}"  # stable ids, so the same chapter always writes the same bytes
    return nb


def _backup_path(out: Path, target: Path) -> Path:
    stamp = datetime.datetime.now().strftime("%Y%m%d-%H%M%S")
    folder = out / BACKUPS
    candidate, n = folder / f"{target.stem}-{stamp}{target.suffix}", 1
    while candidate.exists():
        candidate, n = folder / f"{target.stem}-{stamp}-{n}{target.suffix}", n + 1
    return candidate


def write_edition(out: Path, student: bool = False, force: bool = False, root: Path = ROOT) -> list[Written]:
    """Write each chapter as an .ipynb into ``out``, never losing a reader's changes.

    A notebook whose bytes differ from both the new text and the hash recorded
    in ``out/MANIFEST`` when it was last written (or that has no recorded hash)
    counts as changed by its reader: it is kept, unless ``force``, which first
    copies it to ``out/backups/``.
    """
    import jupytext

    out.mkdir(parents=True, exist_ok=True)
    manifest_path = out / MANIFEST
    try:
        manifest = json.loads(manifest_path.read_text()) if manifest_path.exists() else {}
    except json.JSONDecodeError:
        manifest = {}  # an unreadable manifest vouches for nothing: every differing file counts as changed
    report = []
    for path in chapters(root):
        target = out / f"{path.stem}.ipynb"
        data = jupytext.writes(chapter_notebook(path, student), fmt="ipynb").encode()
        if not data.endswith(b"\n"):
            data += b"\n"
        backup, status = None, "new"
        if target.exists():
            current = target.read_bytes()
            if current == data:
                status = "unchanged"
            elif manifest.get(target.name) == _digest(current):
                status = "refreshed"
            elif force:
                backup = _backup_path(out, target)
                backup.parent.mkdir(exist_ok=True)
                shutil.copy2(target, backup)
                status = "replaced"
            else:
                status = "kept"
        if status != "kept":
            if status != "unchanged":
                target.write_bytes(data)
            manifest[target.name] = _digest(data)
        report.append(Written(target, status, backup))
        manifest_path.write_text(json.dumps(manifest, indent=1, sort_keys=True) + "\n")
    return report


def write_notebooks(out: Path, student: bool = False, root: Path = ROOT, force: bool = False) -> list[Path]:
    """Write each chapter as an .ipynb into ``out`` (see :func:`write_edition`); returns every chapter's path."""
    return [w.path for w in write_edition(out, student=student, force=force, root=root)]


def describe(report: list[Written], edition: str) -> str:
    """What :func:`write_edition` did, as the lines a reader sees."""
    lines = []
    for w in report:
        if w.status == "kept":
            lines.append(f"kept      {w.path}: you changed it since it was written, so it was left as it is")
        elif w.status == "replaced":
            lines.append(f"replaced  {w.path} (your copy is in {w.backup})")
        else:
            lines.append(f"{w.status:<9} {w.path}")
    kept = [w for w in report if w.status == "kept"]
    if kept:
        lines.append(f"{len(kept)} notebook(s) kept with your changes. To replace them with the current chapters "
                     f"(a timestamped backup of each goes to {kept[0].path.parent / BACKUPS}/), run "
                     f"`python -m lunarlab.book {edition} --force`"
                     + (" or `make student FORCE=1`." if edition == "student" else "."))
    return "\n".join(lines)


# Extensions that jupyter-book loads without saying whether Sphinx may read documents in
# parallel, so that Sphinx reads one document (and executes one chapter) at a time. Both were
# read (sphinx-multitoc-numbering 0.1.3, sphinx-mathjax-offline 0.0.2): neither keeps state per
# document. The first replaces the numbering of sections, which runs in the main process after
# all documents are read; the second sets MathJax's path and copies its files after the build.
PARALLEL_READ_SAFE = ("sphinx_multitoc_numbering", "sphinx-mathjax-offline")


def setup(app) -> dict:
    """Sphinx extension (``_config.yml`` lists ``lunarlab.book``): declares the extensions of
    :data:`PARALLEL_READ_SAFE` safe for parallel reading, once every extension is loaded."""
    def declare(app) -> None:
        for name in PARALLEL_READ_SAFE:
            extension = app.extensions.get(name)
            if extension is not None and extension.parallel_read_safe is None:
                extension.parallel_read_safe = True

    app.connect("builder-inited", declare)
    return {"parallel_read_safe": True, "parallel_write_safe": True}


def build_html(jobs: int = 1, root: Path = ROOT) -> bool:
    """Build the book in ``root`` into ``root/_build/html``, as ``jupyter-book build ROOT -W
    --keep-going`` does, with ``jobs`` reader processes (jupyter-book's command has no option
    for it). Each executes its share of the chapters: Sphinx deals the documents, in the order
    of their names, into chunks of ``len(documents) // jobs`` and reads ``jobs`` chunks at a
    time (with fewer than 6 documents to read it reads them one by one). A chapter that needs a
    model another one is training waits for it (the cache's lock), so a fresh clone trains each
    model once, side by side with the chapters that need none. True if the build succeeded,
    warnings included."""
    import warnings

    from jupyter_book.sphinx import build_sphinx

    from . import kernels

    if jobs < 1:
        raise ValueError(f"jobs must be at least 1, got {jobs}")
    kernels.use_ipc()  # reader processes start kernels side by side: no TCP port race between them
    # sphinx-external-toc looks at every object in memory, torch's deprecated alias included
    warnings.filterwarnings("ignore", message=r"`torch\.distributed\.reduce_op` is deprecated", category=FutureWarning)
    result = build_sphinx(root, root / "_build" / "html", use_external_toc=True, noconfig=True,
                          path_config=str(root / "_config.yml"),
                          confoverrides={"external_toc_path": str(root / "_toc.yml"), "latex_individualpages": False},
                          builder="html", warningiserror=True, keep_going=True, jobs=jobs)
    return result == 0


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m lunarlab.book", description=__doc__.split("\n\n")[0])
    parser.add_argument("command", choices=["notebooks", "student", "html"],
                        help="notebooks: the full chapters; student: solutions removed; html: build the book")
    parser.add_argument("--jobs", type=int, default=1,
                        help="html: chapters executed side by side (Sphinx reader processes, default 1)")
    parser.add_argument("--out", type=Path,
                        help=f"output folder (default {NOTEBOOKS_DIR.relative_to(ROOT)} or {STUDENT_DIR.relative_to(ROOT)})")
    parser.add_argument("--force", action="store_true",
                        help="also replace notebooks you changed, keeping a timestamped backup of each")
    args = parser.parse_args(argv)
    if args.command == "html":
        if args.jobs < 1:
            parser.error(f"--jobs must be at least 1, got {args.jobs}")
        if not build_html(args.jobs):
            raise SystemExit("The build failed or gave warnings (see above).")
        return
    student = args.command == "student"
    out = args.out or (STUDENT_DIR if student else NOTEBOOKS_DIR)
    print(describe(write_edition(out, student=student, force=args.force), args.command))


if __name__ == "__main__":
    main()
