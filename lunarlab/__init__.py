"""lunarlab: the library behind the course *How robots learn, on LunarLander*.

Importing the package sets torch to one thread per process: on the 2-core
machines this course runs on, torch's default of two threads makes small
networks tens of times slower (see the developers' notes).
"""

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import torch  # noqa: E402

torch.set_num_threads(1)

__version__ = "0.1.0"
