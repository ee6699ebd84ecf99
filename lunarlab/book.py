"""Plumbing for the book itself: glued numbers, the chapter list, the editions.

* :func:`glue` puts a computed number into the prose (myst-nb's glue, with
  numpy scalars turned into plain Python numbers so that formats like ``:.1f``
  work).
* :func:`chapters` reads ``_toc.yml``: the executable chapters, in order.
* ``python -m lunarlab.book notebooks|student`` writes every chapter as an
  ``.ipynb``: the full edition, or the student edition with the solutions
  (gated ``solution-start`` ... ``solution-end`` blocks) removed.
"""

from __future__ import annotations

import argparse
import re
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parent.parent


def glue(name: str, value: Any) -> Any:
    """Glue ``value`` under ``name`` for ``{glue:text}`` in the prose; returns it."""
    from myst_nb import glue as _glue

    if isinstance(value, np.generic):
        value = value.item()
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


def write_notebooks(out: Path, student: bool = False, root: Path = ROOT) -> list[Path]:
    """Write each chapter as an .ipynb into ``out`` (solutions stripped for students)."""
    import jupytext

    out.mkdir(parents=True, exist_ok=True)
    written = []
    for path in chapters(root):
        text = path.read_text()
        if student:
            text = strip_solutions(text)
            if "{solution-start}" in text or "{solution-end}" in text:
                raise ValueError(f"{path.name}: a solution block is not closed properly")
        nb = jupytext.reads(text, fmt="md:myst")
        target = out / f"{path.stem}.ipynb"
        jupytext.write(nb, target, fmt="ipynb")
        written.append(target)
    return written


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m lunarlab.book", description=__doc__.split("\n\n")[0])
    parser.add_argument("edition", choices=["notebooks", "student"],
                        help="notebooks: the full chapters; student: solutions removed")
    parser.add_argument("--out", type=Path, help="output folder (default _build/notebooks or _build/student)")
    args = parser.parse_args(argv)
    out = args.out or ROOT / "_build" / ("student" if args.edition == "student" else "notebooks")
    for path in write_notebooks(out, student=args.edition == "student"):
        print(f"wrote {path}")


if __name__ == "__main__":
    main()
