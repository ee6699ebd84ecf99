import dataclasses
import multiprocessing
import os
import time
import warnings

import pytest
import torch

from lunarlab import artifacts


@dataclasses.dataclass(frozen=True)
class Cfg:
    size: int = 3


@pytest.fixture(autouse=True)
def tmp_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("LUNARLAB_CACHE", str(tmp_path))
    return tmp_path


def counting_build():
    calls = []

    def build(cfg):
        calls.append(cfg)
        return {"weights": torch.ones(cfg.size), "history": [1.0, 2.0]}

    return build, calls


def test_builds_once_then_loads():
    build, calls = counting_build()
    a = artifacts.cached("thing", Cfg(), build)
    b = artifacts.cached("thing", Cfg(), build)
    assert len(calls) == 1
    assert torch.equal(a["weights"], b["weights"]) and b["history"] == [1.0, 2.0]


def test_key_depends_on_config_and_code():
    build, calls = counting_build()
    artifacts.cached("thing", Cfg(3), build)
    artifacts.cached("thing", Cfg(4), build)
    assert len(calls) == 2
    k1 = artifacts.cache_key("x", Cfg(), [counting_build])
    k2 = artifacts.cache_key("x", Cfg(), [test_builds_once_then_loads])
    assert k1 != k2


def test_corrupt_entry_is_rebuilt_with_a_warning(tmp_cache):
    build, calls = counting_build()
    artifacts.cached("thing", Cfg(), build)
    (entry,) = tmp_cache.glob("thing-*.pt")
    entry.write_bytes(b"this is not a checkpoint")
    with pytest.warns(RuntimeWarning, match="could not be loaded.*rebuilding"):
        again = artifacts.cached("thing", Cfg(), build)
    assert len(calls) == 2 and torch.equal(again["weights"], torch.ones(3))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        artifacts.cached("thing", Cfg(), build)  # repaired: loads silently
    assert len(calls) == 2


def test_unsafe_pickles_are_refused_and_rebuilt(tmp_cache):
    build, calls = counting_build()
    artifacts.cached("thing", Cfg(), build)
    (entry,) = tmp_cache.glob("thing-*.pt")
    torch.save({"obj": Cfg()}, entry)  # an arbitrary object: not loadable with weights_only
    with pytest.warns(RuntimeWarning, match="rebuilding"):
        artifacts.cached("thing", Cfg(), build)
    assert len(calls) == 2


def test_failed_build_leaves_no_entry(tmp_cache):
    def broken(cfg):
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        artifacts.cached("thing", Cfg(), broken)
    assert [p.name for p in tmp_cache.iterdir()] == [artifacts.LOCKS]  # no entry, no temporary file


def test_bad_names_and_results():
    with pytest.raises(ValueError, match="name"):
        artifacts.cached("a/b", Cfg(), lambda c: {})
    with pytest.raises(TypeError, match="must return a dict"):
        artifacts.cached("thing", Cfg(), lambda c: [1, 2])
    with pytest.raises(TypeError, match="dataclass instance or a dict"):
        artifacts.cached("thing", 42, lambda c: {})


# ------------------------------------------------------------ what the key covers

def _dqn_key():
    import lunarlab.dqn as dqn
    from lunarlab.dqn import DQNConfig

    return artifacts.cache_key("dqn-expert", DQNConfig(), [*artifacts._default_code(), dqn])


def test_key_covers_evaluate_which_dqn_imports(monkeypatch):
    assert "lunarlab.evaluate" in artifacts.key_modules([__import__("lunarlab.dqn").dqn])
    before = _dqn_key()
    monkeypatch.setitem(artifacts._SOURCES, "lunarlab.evaluate",
                        artifacts._SOURCES["lunarlab.evaluate"] + "\n# an edit\n")
    assert _dqn_key() != before


def test_key_follows_an_import_added_to_a_source(monkeypatch):
    """Each source's imports are parsed once and remembered; a changed source is parsed again."""
    import lunarlab.nets as nets

    assert "lunarlab.rollout" not in artifacts.key_modules([nets])
    monkeypatch.setitem(artifacts._SOURCES, "lunarlab.nets",
                        artifacts._SOURCES["lunarlab.nets"] + "\nfrom .rollout import Episode\n")
    assert "lunarlab.rollout" in artifacts.key_modules([nets])


def test_key_covers_package_versions(monkeypatch):
    before = _dqn_key()
    real = artifacts.package_versions()
    assert set(real) == {"torch", "gymnasium", "numpy", "Box2D"} and "not installed" not in real.values()
    monkeypatch.setattr(artifacts, "package_versions", lambda: {**real, "gymnasium": "0.0.1"})
    assert _dqn_key() != before


@pytest.fixture
def fake_package(tmp_path, monkeypatch):
    """An importable package ``fakepkg`` in a temporary folder, its sources recorded; removed afterwards."""
    import sys

    pkg = tmp_path / "fakepkg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    monkeypatch.syspath_prepend(str(tmp_path))
    artifacts.install_source_hook("fakepkg")
    yield pkg
    sys.meta_path[:] = [f for f in sys.meta_path
                        if not (isinstance(f, artifacts._RecordingFinder) and f.package == "fakepkg")]
    for name in [m for m in sys.modules if m == "fakepkg" or m.startswith("fakepkg.")]:
        del sys.modules[name]
    artifacts._TRIED.difference_update([m for m in artifacts._TRIED if m.startswith("fakepkg.")])


def test_key_is_that_of_the_code_that_ran(fake_package):
    """A module edited after import: the running kernel keeps the old code's key (and
    warns), and only a fresh import of the edited file gets the new one."""
    import importlib
    import sys

    (fake_package / "helper.py").write_text("SCALE = 1\n")
    (fake_package / "algo.py").write_text("from .helper import SCALE\n\ndef build(cfg):\n    return {'x': SCALE}\n")
    algo = importlib.import_module("fakepkg.algo")
    assert artifacts.key_modules([algo]) == ["fakepkg.algo", "fakepkg.helper"]
    old = artifacts.cache_key("thing", Cfg(), [algo])
    (fake_package / "helper.py").write_text("SCALE = 2\n")  # edited after import
    assert artifacts.cache_key("thing", Cfg(), [algo]) == old
    with pytest.warns(RuntimeWarning, match="fakepkg.helper was edited after it was imported"):
        artifacts.cached("thing", Cfg(), algo.build, code=[algo])
    importlib.reload(sys.modules["fakepkg.helper"])  # what a restarted kernel would run
    assert artifacts.cache_key("thing", Cfg(), [algo]) != old


def test_key_covers_a_module_imported_inside_a_function_before_it_runs(fake_package):
    """The key is the same whether or not the process has imported the lazily imported module yet."""
    import importlib
    import sys

    (fake_package / "late.py").write_text("SCALE = 3\n")
    (fake_package / "algo.py").write_text("def build(cfg):\n    from .late import SCALE\n    return {'x': SCALE}\n")
    algo = importlib.import_module("fakepkg.algo")
    assert "fakepkg.late" not in sys.modules
    before = artifacts.cache_key("thing", Cfg(), [algo])
    assert "fakepkg.late" in artifacts.key_modules([algo])
    algo.build(Cfg())
    assert artifacts.cache_key("thing", Cfg(), [algo]) == before


def test_key_says_when_a_module_it_covers_cannot_be_imported(fake_package):
    import importlib

    (fake_package / "broken.py").write_text("import a_package_nobody_installed\n")
    (fake_package / "algo.py").write_text("def build(cfg):\n    from . import broken\n")
    algo = importlib.import_module("fakepkg.algo")
    with pytest.raises(ModuleNotFoundError, match="a_package_nobody_installed"):
        artifacts.key_modules([algo])


def slow_build_that_logs(log):
    def build(cfg):
        with open(log, "a") as f:
            f.write(f"{os.getpid()}\n")
        time.sleep(1.0)
        return {"weights": torch.arange(cfg.size)}

    return build


def test_two_processes_asking_at_once_build_it_once_and_both_get_it(tmp_cache):
    log = tmp_cache / "builds.log"
    build = slow_build_that_logs(log)

    def ask():  # runs in a forked process: exit status 0 if it got the artifact
        os._exit(0 if torch.equal(artifacts.cached("slow", Cfg(), build)["weights"], torch.arange(3)) else 1)

    procs = [multiprocessing.get_context("fork").Process(target=ask) for _ in range(2)]
    for p in procs:
        p.start()
    for p in procs:
        p.join(timeout=60)
    assert [p.exitcode for p in procs] == [0, 0]
    assert len(log.read_text().split()) == 1, "the second process waited for the first one's build"
    assert torch.equal(artifacts.cached("slow", Cfg(), build)["weights"], torch.arange(3))
    assert len(log.read_text().split()) == 1


def test_a_failed_build_frees_the_artifact_for_the_next_one():
    def broken(cfg):
        raise RuntimeError("out of fuel")

    with pytest.raises(RuntimeError, match="out of fuel"):
        artifacts.cached("fragile", Cfg(), broken)
    build, calls = counting_build()
    assert artifacts.cached("fragile", Cfg(), build)["history"] == [1.0, 2.0] and len(calls) == 1


def test_build_log_records_each_build_and_its_nesting(tmp_path, monkeypatch):
    import json
    import subprocess
    import sys
    from pathlib import Path

    log = tmp_path / "builds.jsonl"
    monkeypatch.setenv("LUNARLAB_BUILD_LOG", str(log))

    def inner(cfg):
        time.sleep(0.2)
        return {"x": cfg.size}

    def outer(cfg):
        return {"y": artifacts.cached("inner", cfg, inner)["x"] + 1}

    assert artifacts.cached("outer", Cfg(), outer) == {"y": 4}
    artifacts.cached("outer", Cfg(), outer)                 # loaded: no second line
    rows = [json.loads(line) for line in log.read_text().splitlines()]
    assert [r["artifact"].rsplit("-", 1)[0] for r in rows] == ["inner", "outer"]
    assert [r["depth"] for r in rows] == [1, 0]
    assert rows[0]["seconds"] >= 0.2 and rows[1]["seconds"] >= rows[0]["seconds"]
    # the summary subtracts the nested build from the outer one's own time, and prints both kinds
    import importlib.util

    script = Path(__file__).resolve().parents[1] / "benchmarks" / "build_log.py"
    spec = importlib.util.spec_from_file_location("build_log", script)
    build_log = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(build_log)
    inner_row, outer_row = build_log.own_times([dict(r) for r in rows])
    assert inner_row["own_seconds"] == inner_row["seconds"]
    assert abs(outer_row["own_seconds"] - (outer_row["seconds"] - inner_row["seconds"])) < 1e-9
    out = subprocess.run([sys.executable, str(script), str(log)], capture_output=True, text=True, check=True).stdout
    assert "2 builds" in out and "inner" in out and "outer" in out
