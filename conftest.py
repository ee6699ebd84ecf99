"""Collect the book's MyST chapters for nbval.

nbval only collects ``.ipynb`` files. With ``--nbval-lax`` (or ``--nbval``) this
collector also hands every chapter listed in ``_toc.yml`` to nbval, reading
it with jupytext, so the chapters are run in place (their kernel starts in
``book/``, as in the book build). This relies on nbval's ``IPyNbFile``
reading the notebook with ``nbformat.read`` (nbval 0.11, pinned).

Every kernel the tests start talks over IPC sockets (:mod:`lunarlab.kernels`).
"""

from pathlib import Path

import jupytext
import nbval.plugin
from nbval.plugin import IPyNbFile

from lunarlab import kernels
from lunarlab.book import chapters


class MystNotebook(IPyNbFile):
    def collect(self):
        original = nbval.plugin.nbformat.read
        nbval.plugin.nbformat.read = lambda path, as_version=4: jupytext.read(path, fmt="md:myst")
        try:
            yield from super().collect()
        finally:
            nbval.plugin.nbformat.read = original


_CHAPTERS = {p.resolve() for p in chapters()}


def pytest_configure(config):
    kernels.use_ipc()  # nbval's and the tests' kernels: no TCP port race with the processes beside


def pytest_collect_file(file_path: Path, parent):
    opt = parent.config.option
    if (opt.nbval or opt.nbval_lax) and file_path.suffix == ".md" and file_path.resolve() in _CHAPTERS:
        return MystNotebook.from_parent(parent, path=file_path)
