"""The on-disk cache of trained models and their histories.

``cached(name, config, build)`` returns what ``build(config)`` returns, trained
once and loaded from disk afterwards. The cache key is the config together
with the source code of the modules that produce the artifact, so a changed
algorithm never serves a stale model. Entries are written atomically (a crash
mid-write leaves no half file) and loaded with ``torch.load(weights_only=True)``;
an entry that cannot be read is rebuilt, with a warning.

An artifact is a dict that ``torch.save`` can store under ``weights_only``:
tensors, state dicts, numbers, strings, and lists/tuples/dicts of them.
The cache lives in ``.cache/lunarlab`` inside the checkout (set
``LUNARLAB_CACHE`` to put it elsewhere).
"""

from __future__ import annotations

import dataclasses
import hashlib
import inspect
import json
import os
import tempfile
import warnings
from pathlib import Path
from types import ModuleType
from typing import Any, Callable, Iterable

import torch

_PACKAGE_DIR = Path(__file__).resolve().parent


def cache_dir() -> Path:
    env = os.environ.get("LUNARLAB_CACHE")
    root = Path(env) if env else _PACKAGE_DIR.parent / ".cache" / "lunarlab"
    root.mkdir(parents=True, exist_ok=True)
    return root


def _config_dict(config: Any) -> dict:
    if dataclasses.is_dataclass(config) and not isinstance(config, type):
        return dataclasses.asdict(config)
    if isinstance(config, dict):
        return dict(config)
    raise TypeError(f"a cache config is a dataclass instance or a dict, not {type(config).__name__}")


def cache_key(name: str, config: Any, code: Iterable[ModuleType | Callable] = ()) -> str:
    """A hash of the name, the config and the source of ``code``."""
    h = hashlib.sha256()
    h.update(name.encode())
    h.update(json.dumps(_config_dict(config), sort_keys=True, default=repr).encode())
    for obj in code:
        h.update(inspect.getsource(obj).encode())
    return h.hexdigest()[:16]


def fingerprint(module: torch.nn.Module) -> str:
    """A hash of a network's parameters: part of the key of anything trained from it."""
    h = hashlib.sha256()
    for name, tensor in sorted(module.state_dict().items()):
        h.update(name.encode())
        h.update(tensor.detach().cpu().contiguous().numpy().tobytes())
    return h.hexdigest()[:16]


def _default_code() -> list[ModuleType]:
    from . import envs, nets, rollout

    return [envs, nets, rollout]


def cached(name: str, config: Any, build: Callable[[Any], dict],
           code: Iterable[ModuleType | Callable] = (), refresh: bool = False) -> dict:
    """Return ``build(config)``, computed once per (name, config, code) and then read from disk.

    ``code`` lists the modules or functions whose source the result depends on,
    beyond the environment, network and rollout modules that are always part of
    the key (pass the algorithm's module). ``refresh=True`` rebuilds regardless.
    """
    if not name or any(c in name for c in "/\\ "):
        raise ValueError(f"artifact name {name!r} must be non-empty without slashes or spaces")
    code = [*_default_code(), *code, build]
    path = cache_dir() / f"{name}-{cache_key(name, config, code)}.pt"
    if path.exists() and not refresh:
        try:
            artifact = torch.load(path, weights_only=True)
            if not isinstance(artifact, dict):
                raise TypeError(f"expected a dict, found {type(artifact).__name__}")
            return artifact
        except Exception as err:  # a damaged or foreign file: rebuild it
            warnings.warn(f"cached artifact {path.name} could not be loaded ({err}); rebuilding it",
                          RuntimeWarning, stacklevel=2)
    artifact = build(config)
    if not isinstance(artifact, dict):
        raise TypeError(f"build for {name!r} must return a dict, returned {type(artifact).__name__}")
    save_atomic(artifact, path)
    return artifact


def save_atomic(obj: Any, path: Path) -> None:
    """``torch.save`` to a temporary file beside ``path``, then rename it into place."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name, suffix=".tmp")
    os.close(fd)
    try:
        torch.save(obj, tmp)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)
