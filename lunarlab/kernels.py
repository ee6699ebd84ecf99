"""Jupyter kernels that talk over Unix sockets in a private folder, not over TCP ports.

jupyter_client chooses a kernel's five TCP ports by binding port 0 and closing the socket
again; the kernel binds them only once it has started, a second or more later. Any process
that binds or connects a socket in between can take one of those ports, and the kernel then
dies with ``ZMQError: Address already in use`` (papermill#511, ipykernel#412). ``make test``
executes several chapters side by side, and CI failed on this once (stop 46).
``benchmarks/kernel_starts.py`` measures it: of 900 kernels started six at a time (three runs), 2
died so over TCP (2, 0 and 0 of 300), none of 900 over IPC.

:func:`use_ipc` makes every kernel this process starts from then on (myst-nb's, nbval's,
nbclient's: they all launch through jupyter_client's ``LocalProvisioner``) use the IPC
transport instead: its sockets are files named after its kernel id, in a folder this process
made for them, so no other process and no other kernel can take them. The folder is removed
when the process exits. Nothing is written beside the chapters.

Where IPC is not to be had, kernels stay on TCP: on Windows (libzmq has no IPC there), and
where the temporary folder's path is too long for a socket's address (``sun_path`` holds
104 bytes on macOS, 108 on Linux).
"""

from __future__ import annotations

import atexit
import shutil
import tempfile
from pathlib import Path

_folder: Path | None = None
_decided = False    # use_ipc has run: kernels are on IPC in _folder, or on TCP if it is None
_NAME = 12          # hex digits of the kernel id in its sockets' names: unique in the folder
_ADDRESS_MAX = 100  # bytes of a socket's path, kept under sun_path's 104 (macOS) and 108 (Linux)


def use_ipc() -> Path | None:
    """Start this process's Jupyter kernels on IPC sockets from now on; returns their folder,
    or None where kernels stay on TCP (see above).

    Calling it again changes nothing. A kernel whose manager was configured for IPC already
    keeps its own address."""
    global _folder, _decided
    if _decided:
        return _folder
    _decided = True
    import zmq
    from jupyter_client.provisioning.local_provisioner import LocalProvisioner

    if not zmq.has("ipc"):
        return None
    folder = Path(tempfile.mkdtemp(prefix="lunarlab-kernels-"))
    if len(str(folder / ("0" * _NAME + "-99")).encode()) > _ADDRESS_MAX:
        folder.rmdir()
        return None
    atexit.register(shutil.rmtree, folder, ignore_errors=True)
    launch = LocalProvisioner.pre_launch

    async def pre_launch(self, **kwargs):
        km = self.parent
        if km is not None and km.transport == "tcp":
            km.transport = "ipc"
            km.cache_ports = False  # TCP port numbers: nothing to cache over IPC
            km.ip = str(folder / km.kernel_id.replace("-", "")[:_NAME])  # sockets <ip>-1 ... <ip>-5
        return await launch(self, **kwargs)

    LocalProvisioner.pre_launch = pre_launch
    _folder = folder
    return folder
