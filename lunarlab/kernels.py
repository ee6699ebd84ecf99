"""Jupyter kernels that talk over Unix sockets in a private folder, not over TCP ports.

jupyter_client chooses a kernel's five TCP ports by binding port 0 and closing the socket
again; the kernel binds them only once it has started, a second or more later. Any process
that binds or connects a socket in between can take one of those ports, and the kernel then
dies with ``ZMQError: Address already in use`` (papermill#511, ipykernel#412). ``make test``
executes several chapters side by side, and CI failed on this once (stop 46).

:func:`use_ipc` makes every kernel this process starts from then on (myst-nb's, nbval's,
nbclient's: they all launch through jupyter_client's ``LocalProvisioner``) use the IPC
transport instead: its sockets are files named after its kernel id, in a folder this process
made for them, so no other process and no other kernel can take them. The folder is removed
when the process exits. Nothing is written beside the chapters.
"""

from __future__ import annotations

import atexit
import shutil
import tempfile
from pathlib import Path

_folder: Path | None = None


def use_ipc() -> Path:
    """Start this process's Jupyter kernels on IPC sockets from now on; returns their folder.

    Calling it again changes nothing. A kernel whose manager was configured for IPC already
    keeps its own address."""
    global _folder
    if _folder is not None:
        return _folder
    from jupyter_client.provisioning.local_provisioner import LocalProvisioner

    folder = Path(tempfile.mkdtemp(prefix="lunarlab-kernels-"))
    atexit.register(shutil.rmtree, folder, ignore_errors=True)
    launch = LocalProvisioner.pre_launch

    async def pre_launch(self, **kwargs):
        km = self.parent
        if km is not None and km.transport == "tcp":
            km.transport = "ipc"
            km.cache_ports = False  # TCP port numbers: nothing to cache over IPC
            km.ip = str(folder / km.kernel_id)  # the sockets are <ip>-1 ... <ip>-5
        return await launch(self, **kwargs)

    LocalProvisioner.pre_launch = pre_launch
    _folder = folder
    return folder
