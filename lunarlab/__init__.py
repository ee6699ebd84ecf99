"""lunarlab: the library behind the course *How robots learn, on LunarLander*.

Importing the package sets torch to one thread per process: on the 2-core
machines this course runs on, torch's default of two threads makes small
networks tens of times slower (see the developers' notes). It also starts
recording the source of each ``lunarlab`` module as it is imported, for the
model cache's key (:mod:`lunarlab.artifacts`).
"""

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import torch  # noqa: E402

torch.set_num_threads(1)

# Keep the source every lunarlab module runs from: it is part of the model cache's key.
from pathlib import Path as _Path  # noqa: E402

from .artifacts import install_source_hook as _install_source_hook, record_source as _record_source  # noqa: E402

_record_source(__name__, __file__, _Path(__file__).read_text())
_install_source_hook(__name__)

__version__ = "0.1.0"
