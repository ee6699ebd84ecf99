"""Kernels started side by side: how many die at start, over TCP and over IPC (lunarlab.kernels).

    .venv/bin/python benchmarks/kernel_starts.py [--processes 6] [--starts 50]

Each of ``--processes`` processes starts a Jupyter kernel ``--starts`` times in a row, waits
until it answers, and shuts it down; once with jupyter_client's TCP ports, once with
:func:`lunarlab.kernels.use_ipc`. Prints the outcomes of each. Over TCP a kernel can lose one
of its ports to another process in the second between the client choosing it and the kernel
binding it; over IPC its sockets are files of its own.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import time
from collections import Counter


def starts(transport: str, n: int) -> Counter:
    from jupyter_client.manager import KernelManager

    from lunarlab import kernels

    if transport == "ipc" and kernels.use_ipc() is None:
        raise SystemExit("IPC is not available here (see lunarlab.kernels)")
    out = Counter()
    for _ in range(n):
        km = KernelManager(kernel_name="python3")
        try:
            km.start_kernel()
            client = km.client()
            client.start_channels()
            client.wait_for_ready(timeout=60)
            client.stop_channels()
            out["answered"] += 1
        except RuntimeError as exc:  # died at start, or did not answer
            out[str(exc)] += 1
        finally:
            km.shutdown_kernel(now=True)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--processes", type=int, default=6)
    parser.add_argument("--starts", type=int, default=50, help="kernels started by each process")
    args = parser.parse_args()
    for transport in ("tcp", "ipc"):
        start = time.perf_counter()
        with mp.get_context("spawn").Pool(args.processes) as pool:
            total = sum(pool.starmap(starts, [(transport, args.starts)] * args.processes), Counter())
        print(f"{transport}: {dict(total)} in {time.perf_counter() - start:.0f} s", flush=True)


if __name__ == "__main__":
    main()
