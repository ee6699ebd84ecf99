"""Time every chapter's execution, cold (empty model cache) and warm.

Prints one row per chapter listed in _toc.yml: seconds to execute it with an
empty artifact cache (everything it needs is trained), then again with the
cache the cold run left (everything loads). The design budgets: a full build
from a clean clone in 40 minutes or less, a warm rebuild in 5 minutes or less
(this script times execution only; the Sphinx build adds about half a minute).

    .venv/bin/python benchmarks/chapter_times.py [--cache DIR]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time

import jupytext
from nbclient import NotebookClient

from lunarlab import kernels
from lunarlab.book import ROOT, chapters


def run(path, cache: str) -> float:
    nb = jupytext.read(path, fmt="md:myst")
    os.environ["LUNARLAB_CACHE"] = cache  # inherited by the kernel
    os.environ["LUNARLAB_PROGRESS"] = "0"  # as in the book build
    start = time.perf_counter()
    NotebookClient(nb, timeout=3600, kernel_name="python3",
                   resources={"metadata": {"path": str(path.parent)}}).execute()
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--cache", help="cache folder to start from (default: a new empty one)")
    args = parser.parse_args()
    cache = args.cache or tempfile.mkdtemp(prefix="lunarlab-bench-")
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    kernels.use_ipc()
    rows = []
    for path in chapters():
        cold = run(path, cache)
        warm = run(path, cache)
        rows.append((path.stem, cold, warm))
        print(f"{path.stem:28s} cold {cold:7.1f} s   warm {warm:6.1f} s", flush=True)
    total_cold = sum(r[1] for r in rows)
    total_warm = sum(r[2] for r in rows)
    print(f"{'all chapters':28s} cold {total_cold:7.1f} s   warm {total_warm:6.1f} s")
    print(f"budgets: cold build <= 2400 s ({'met' if total_cold <= 2400 else 'MISSED'} by execution alone), "
          f"warm rebuild <= 300 s ({'met' if total_warm <= 300 else 'MISSED'} by execution alone)")
    print(f"cache used: {cache}")


if __name__ == "__main__":
    main()
