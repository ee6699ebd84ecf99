"""The on-disk cache of trained models and their histories.

``cached(name, config, build)`` returns what ``build(config)`` returns, trained
once and loaded from disk afterwards. The cache key is the config together
with the source code of the modules that produce the artifact and of every
``lunarlab`` module those import, directly or not, anywhere in their source
(``evaluate`` included: it chooses checkpoints; a module imported inside a
function is imported when the key is made, so the key does not depend on what
the process ran before), and the versions of torch, gymnasium, numpy and Box2D.
So a changed algorithm, evaluation or package never serves a stale model.

The source in the key is the source that *ran*: importing ``lunarlab``
installs an import hook that keeps the text each ``lunarlab`` module was
executed from. A kernel that imported the library before an edit therefore
keys its results by the old code (and warns that the file on disk changed),
instead of storing old results under the new code's key. Entries are written atomically (a crash
mid-write leaves no half file) and loaded with ``torch.load(weights_only=True)``;
an entry that cannot be read is rebuilt, with a warning.
Two processes that ask for the same missing artifact at once (nbval beside the
book build) build it once: the second waits on a lock file (``.locks/`` in the
cache folder) and then loads what the first saved.

An artifact is a dict that ``torch.save`` can store under ``weights_only``:
tensors, state dicts, numbers, strings, and lists/tuples/dicts of them.
The cache lives in ``.cache/lunarlab`` inside the checkout (set
``LUNARLAB_CACHE`` to put it elsewhere). With ``LUNARLAB_BUILD_LOG`` set to a
file, every build appends one JSON line to it: the artifact, its wall-clock and
CPU seconds (this process and the workers it forked), and how deep inside other
builds it ran (``benchmarks/build_log.py`` sums a log up).
"""

from __future__ import annotations

import ast
import contextlib
import dataclasses
import functools
import hashlib
import importlib.abc
import importlib.machinery
import importlib.metadata
import inspect
import json
import os
import sys
import tempfile
import time
import warnings
from pathlib import Path
from types import ModuleType
from typing import Any, Callable, Iterable

import torch
from filelock import FileLock, Timeout

_PACKAGE_DIR = Path(__file__).resolve().parent

# ------------------------------------------------------------ the source that ran

_SOURCES: dict[str, str] = {}    # module name -> the source text it was executed from
_PATHS: dict[str, str] = {}      # module name -> its file
# The cache's own machinery and the book's plumbing do not change what is computed.
NOT_IN_KEY = frozenset({"lunarlab.artifacts", "lunarlab.book", "lunarlab.progress"})
KEY_PACKAGES = ("torch", "gymnasium", "numpy", "Box2D")


class _RecordingLoader(importlib.machinery.SourceFileLoader):
    """Compiles a module from its source file (never a stale .pyc) and keeps that source."""

    def get_code(self, fullname):
        source = self.get_data(self.path)
        record_source(fullname, self.path, source.decode("utf-8"))
        return self.source_to_code(source, self.path)


class _RecordingFinder(importlib.abc.MetaPathFinder):
    def __init__(self, package: str):
        self.package = package

    def find_spec(self, fullname, path, target=None):
        if not fullname.startswith(self.package + "."):
            return None
        spec = importlib.machinery.PathFinder.find_spec(fullname, path)
        if spec is not None and type(spec.loader) is importlib.machinery.SourceFileLoader:
            spec.loader = _RecordingLoader(fullname, spec.origin)
        return spec


def record_source(name: str, path: str, source: str) -> None:
    _SOURCES[name], _PATHS[name] = source, str(path)


def install_source_hook(package: str) -> None:
    """Keep the source of every submodule of ``package`` imported from now on."""
    if not any(isinstance(f, _RecordingFinder) and f.package == package for f in sys.meta_path):
        sys.meta_path.insert(0, _RecordingFinder(package))


@functools.lru_cache(maxsize=None)
def _imported_names(source: str, package: str) -> frozenset[str]:
    """Every module name ``source`` imports, anywhere in the file (``package``: where it lives).
    Parsing is most of what a cache lookup costs, so each source is parsed once."""
    found = set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.rsplit(".", node.level - 1)[0] if node.level > 1 else package
                base = f"{base}.{node.module}" if node.module else base
            else:
                base = node.module or ""
            found.add(base)
            found.update(f"{base}.{alias.name}" for alias in node.names)
    for candidate in list(found):  # `import a.b.c` also imports a and a.b
        parts = candidate.split(".")
        found.update(".".join(parts[:i]) for i in range(1, len(parts)))
    return frozenset(found)


_TRIED: set[str] = set()   # names _import_recorded has imported, or found not to be modules


def _import_recorded(name: str) -> None:
    """Import ``name`` if it is a module of a package whose sources are recorded, so that its
    source is recorded too: a module imported inside a function is then in the key before that
    function first runs, and a key never depends on what the process happened to import before."""
    if name in _TRIED:
        return
    packages = [f.package for f in sys.meta_path if isinstance(f, _RecordingFinder)]
    if not any(name.startswith(p + ".") for p in packages):
        return
    try:
        importlib.import_module(name)
    except ModuleNotFoundError as e:
        if e.name != name:   # the module exists but needs one that does not: say so
            raise
        # else ``name`` is something a module defines (``from .rollout import Episode``)
    _TRIED.add(name)


def _imports(name: str) -> set[str]:
    """The modules ``name``'s recorded source imports, anywhere in the file (imported now if not yet)."""
    package = name if _PATHS[name].endswith("__init__.py") else name.rpartition(".")[0]
    names = _imported_names(_SOURCES[name], package)
    for m in names - _SOURCES.keys():
        _import_recorded(m)
    return {m for m in names if m in _SOURCES and m != name}


def dependencies(modules: Iterable[str]) -> list[str]:
    """``modules`` and every recorded module they import, directly or not, sorted."""
    todo, seen = [m for m in modules if m in _SOURCES], set()
    while todo:
        m = todo.pop()
        if m not in seen:
            seen.add(m)
            todo.extend(_imports(m))
    return sorted(seen - NOT_IN_KEY)


def package_versions() -> dict[str, str]:
    """The versions of the packages whose behaviour the trained models depend on."""
    versions = {}
    for dist in KEY_PACKAGES:
        try:
            versions[dist] = importlib.metadata.version(dist)
        except importlib.metadata.PackageNotFoundError:
            versions[dist] = "not installed"
    return versions


def _check_unchanged(names: Iterable[str]) -> None:
    for name in names:
        try:
            on_disk = Path(_PATHS[name]).read_text()
        except OSError:
            continue
        if on_disk != _SOURCES[name]:
            warnings.warn(f"{name} was edited after it was imported: results are keyed by (and computed "
                          f"with) the code that is running; restart the kernel to use the edit",
                          RuntimeWarning, stacklevel=3)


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


def key_modules(code: Iterable[ModuleType | Callable]) -> list[str]:
    """The recorded modules an artifact made by ``code`` depends on: the modules
    in ``code``, those that define its functions, and everything they import."""
    names = [obj.__name__ if isinstance(obj, ModuleType) else getattr(obj, "__module__", None) for obj in code]
    return dependencies(n for n in names if n)


def cache_key(name: str, config: Any, code: Iterable[ModuleType | Callable] = ()) -> str:
    """A hash of the name, the config, the source that ran of every module ``code``
    depends on (see :func:`key_modules`), and :func:`package_versions`.

    A function defined outside the recorded modules (in a notebook, say) adds its
    own source, or its bytecode where no source can be found."""
    code = list(code)
    h = hashlib.sha256()
    h.update(name.encode())
    h.update(json.dumps(_config_dict(config), sort_keys=True, default=repr).encode())
    for module in key_modules(code):
        h.update(module.encode())
        h.update(_SOURCES[module].encode())
    for obj in code:
        module = obj.__name__ if isinstance(obj, ModuleType) else getattr(obj, "__module__", None)
        if module in _SOURCES:
            if not isinstance(obj, ModuleType):
                h.update(obj.__qualname__.encode())
            continue
        try:
            h.update(inspect.getsource(obj).encode())
        except (OSError, TypeError):
            code_obj = getattr(obj, "__code__", None)
            h.update(code_obj.co_code if code_obj is not None else repr(obj).encode())
    h.update(json.dumps(package_versions(), sort_keys=True).encode())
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


LOCKS = ".locks"   # inside the cache folder: one lock file per artifact ever built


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
    _check_unchanged(key_modules(code))
    path = cache_dir() / f"{name}-{cache_key(name, config, code)}.pt"
    if not refresh and (artifact := _load(path)) is not None:
        return artifact
    # one builder per artifact (see the module's docstring)
    (path.parent / LOCKS).mkdir(exist_ok=True)
    lock = FileLock(path.parent / LOCKS / f"{path.name}.lock")
    try:
        lock.acquire(timeout=0)
    except Timeout:
        from .progress import progress_enabled

        if progress_enabled():  # as quiet as a progress bar in the book build and nbval
            print(f"{path.name}: another process is building it; waiting for it", flush=True)
        lock.acquire()
    try:
        if not refresh and (artifact := _load(path, warn=False)) is not None:  # built while we waited
            return artifact
        with _logged_build(path.name):
            artifact = build(config)
        if not isinstance(artifact, dict):
            raise TypeError(f"build for {name!r} must return a dict, returned {type(artifact).__name__}")
        save_atomic(artifact, path)
        return artifact
    finally:
        lock.release()


_DEPTH = [0]     # builds running in this process, one inside another


@contextlib.contextmanager
def _logged_build(artifact: str):
    """Time one build; with ``LUNARLAB_BUILD_LOG`` set, append it there as a JSON line."""
    from .workers import cpu_seconds

    log = os.environ.get("LUNARLAB_BUILD_LOG")
    wall, cpu = time.time(), cpu_seconds()
    _DEPTH[0] += 1
    try:
        yield
    finally:
        _DEPTH[0] -= 1
        if log:
            line = {"artifact": artifact, "started": round(wall, 1), "seconds": round(time.time() - wall, 2),
                    "cpu_seconds": round(cpu_seconds() - cpu, 2), "depth": _DEPTH[0], "pid": os.getpid(),
                    "ppid": os.getppid()}
            with open(log, "a") as f:     # one short line per write: lines of two processes do not mix
                f.write(json.dumps(line) + "\n")


def _load(path: Path, warn: bool = True) -> dict | None:
    """The artifact stored at ``path``; None if there is none or it cannot be read (``warn``: say so)."""
    if not path.exists():
        return None
    try:
        artifact = torch.load(path, weights_only=True)
        if not isinstance(artifact, dict):
            raise TypeError(f"expected a dict, found {type(artifact).__name__}")
        return artifact
    except Exception as err:  # a damaged or foreign file: rebuild it
        if warn:
            warnings.warn(f"cached artifact {path.name} could not be loaded ({err}); rebuilding it",
                          RuntimeWarning, stacklevel=3)
        return None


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
