"""Progress bars for long work: a widget in Jupyter, a text bar in a terminal, none in the book.

Every long loop of the library (training, sweeps, planning) takes its bar from
:func:`progress_bar`, which is ``tqdm.auto.tqdm``: in a notebook it draws a
widget (``ipywidgets``), in a terminal a text bar. The book build and nbval set
``LUNARLAB_PROGRESS=0`` (see the Makefile), so the pages they write keep no
progress debris, whether the models are trained during the build or loaded.
"""

from __future__ import annotations

import os
import sys

from tqdm.auto import tqdm


def progress_enabled() -> bool:
    """False when the environment says ``LUNARLAB_PROGRESS=0`` (the book build, nbval)."""
    return os.environ.get("LUNARLAB_PROGRESS", "1").strip().lower() not in ("0", "false", "no", "off")


def progress_bar(iterable=None, *, disable: bool = False, **kwargs):
    """A ``tqdm.auto`` bar, silent when :func:`progress_enabled` is False or ``disable`` is set."""
    kwargs.setdefault("file", sys.stdout)
    kwargs.setdefault("mininterval", 5.0)
    kwargs.setdefault("dynamic_ncols", True)
    return tqdm(iterable, disable=disable or not progress_enabled(), **kwargs)
