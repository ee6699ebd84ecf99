import dataclasses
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
    assert list(tmp_cache.iterdir()) == []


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


def test_key_covers_package_versions(monkeypatch):
    before = _dqn_key()
    real = artifacts.package_versions()
    assert set(real) == {"torch", "gymnasium", "numpy", "Box2D"} and "not installed" not in real.values()
    monkeypatch.setattr(artifacts, "package_versions", lambda: {**real, "gymnasium": "0.0.1"})
    assert _dqn_key() != before


def test_key_is_that_of_the_code_that_ran(tmp_path, monkeypatch):
    """A module edited after import: the running kernel keeps the old code's key (and
    warns), and only a fresh import of the edited file gets the new one."""
    import importlib
    import sys

    pkg = tmp_path / "fakepkg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "helper.py").write_text("SCALE = 1\n")
    (pkg / "algo.py").write_text("from .helper import SCALE\n\ndef build(cfg):\n    return {'x': SCALE}\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    artifacts.install_source_hook("fakepkg")
    try:
        algo = importlib.import_module("fakepkg.algo")
        assert artifacts.key_modules([algo]) == ["fakepkg.algo", "fakepkg.helper"]
        old = artifacts.cache_key("thing", Cfg(), [algo])
        (pkg / "helper.py").write_text("SCALE = 2\n")  # edited after import
        assert artifacts.cache_key("thing", Cfg(), [algo]) == old
        with pytest.warns(RuntimeWarning, match="fakepkg.helper was edited after it was imported"):
            artifacts.cached("thing", Cfg(), algo.build, code=[algo])
        importlib.reload(sys.modules["fakepkg.helper"])  # what a restarted kernel would run
        assert artifacts.cache_key("thing", Cfg(), [algo]) != old
    finally:
        sys.meta_path[:] = [f for f in sys.meta_path
                            if not (isinstance(f, artifacts._RecordingFinder) and f.package == "fakepkg")]
        for name in [m for m in sys.modules if m == "fakepkg" or m.startswith("fakepkg.")]:
            del sys.modules[name]
