"""Kernels over IPC sockets (lunarlab.kernels): no TCP ports to race for, nothing left behind."""

import json
import threading

import nbformat
from nbclient import NotebookClient

from lunarlab import kernels


def test_kernels_talk_over_ipc_in_the_private_folder_and_leave_nothing(tmp_path):
    folder = kernels.use_ipc()  # conftest called it already: the same folder
    assert kernels.use_ipc() == folder and folder.is_dir()
    seen = {}
    code = ("import json, os\n"
            "from ipykernel.kernelapp import IPKernelApp\n"
            "app = IPKernelApp.instance()\n"
            "print(json.dumps({'transport': app.transport, 'ip': app.ip, 'cwd': os.getcwd()}))")

    def run(i):
        nb = nbformat.v4.new_notebook(cells=[nbformat.v4.new_code_cell(code)])
        NotebookClient(nb, timeout=120, kernel_name="python3",
                       resources={"metadata": {"path": str(tmp_path)}}).execute()
        seen[i] = json.loads(nb.cells[0].outputs[0]["text"])

    threads = [threading.Thread(target=run, args=(i,)) for i in range(3)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert sorted(seen) == [0, 1, 2]
    assert {s["transport"] for s in seen.values()} == {"ipc"}
    ips = {s["ip"] for s in seen.values()}
    assert len(ips) == 3 and all(ip.startswith(str(folder) + "/") for ip in ips)
    assert {s["cwd"] for s in seen.values()} == {str(tmp_path)}
    assert list(tmp_path.iterdir()) == []  # no socket files beside the notebook
    assert list(folder.iterdir()) == []  # each kernel's sockets removed when it shut down


def test_kernels_stay_on_tcp_where_a_socket_path_would_be_too_long(tmp_path, monkeypatch):
    from jupyter_client.provisioning.local_provisioner import LocalProvisioner

    launch = LocalProvisioner.pre_launch
    long = tmp_path / ("x" * 90)
    long.mkdir()
    monkeypatch.setattr(kernels, "_decided", False)
    monkeypatch.setattr(kernels, "_folder", None)
    monkeypatch.setattr(kernels.tempfile, "tempdir", str(long))
    assert kernels.use_ipc() is None
    assert kernels.use_ipc() is None and kernels._decided
    assert LocalProvisioner.pre_launch is launch  # not wrapped again
    assert list(long.iterdir()) == []             # the folder it tried is gone
