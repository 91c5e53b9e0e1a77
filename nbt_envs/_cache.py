"""The disk cache of the inference tables (candidates and first-contact travel).

A configuration's tables take seconds to compute and never change, so they are kept in
``~/.cache/nbt_envs`` (or ``$NBT_ENVS_CACHE``; ``off`` disables it) between processes,
one ``.npz`` per configuration. The file name carries a fingerprint of everything the
tables depend on: the configuration, the task's spec, its MJCF and the package's, the
source of every module the precompute imports (found by walking the imports of
:mod:`nbt_envs.tables`, so a new module is never missed), and the versions of numpy
and MuJoCo.
"""

from __future__ import annotations

import ast
import functools
import hashlib
import inspect
import os
import warnings
from pathlib import Path

import mujoco
import numpy as np

from nbt_envs.actions import TouchAction

_PACKAGE = Path(__file__).resolve().parent


def cache_dir() -> Path | None:
    """Where the precompute is kept between processes: ``$NBT_ENVS_CACHE`` (``off`` to
    disable), else ``~/.cache/nbt_envs``."""
    env = os.environ.get("NBT_ENVS_CACHE")
    if env == "off":
        return None
    return Path(env) if env else Path.home() / ".cache" / "nbt_envs"


def _module_file(name: str) -> Path | None:
    parts = name.split(".")[1:]
    base = _PACKAGE.joinpath(*parts)
    for f in (base.with_suffix(".py"), base / "__init__.py"):
        if f.is_file():
            return f
    return None


def package_imports(path: Path) -> set[str]:
    """The ``nbt_envs`` modules a source file imports (absolute imports, any depth)."""
    tree = ast.parse(path.read_text(), filename=str(path))
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names if a.name.split(".")[0] == "nbt_envs")
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0 \
                and node.module.split(".")[0] == "nbt_envs":
            out.add(node.module)
            out.update(f"{node.module}.{a.name}" for a in node.names
                       if _module_file(f"{node.module}.{a.name}") is not None)
    return out


@functools.lru_cache(maxsize=None)
def module_closure(root: str) -> tuple[Path, ...]:
    """The source files of ``root`` and of every ``nbt_envs`` module it imports,
    transitively, sorted."""
    seen: dict[str, Path] = {}
    todo = [root]
    while todo:
        name = todo.pop()
        f = _module_file(name)
        if name in seen or f is None:
            continue
        seen[name] = f
        todo.extend(package_imports(f))
    return tuple(sorted(seen.values()))


def fingerprint(key, spec) -> str:
    """A hash of everything the tables of ``key`` (task name, spacing, action set) of
    ``spec`` depend on (see the module docstring)."""
    h = hashlib.sha256(repr(key).encode())
    h.update(repr(spec.fingerprint_fields()).encode())
    files = sorted((_PACKAGE / "xml").glob("**/*.xml")) + list(module_closure("nbt_envs.tables"))
    files += [Path(p) for p in spec.scene_files()]
    source = inspect.getsourcefile(spec.paper_actions)
    if source is not None:
        files.append(Path(source))
    for f in files:
        h.update(f.read_bytes())
    h.update(f"{np.__version__} {mujoco.__version__}".encode())
    return h.hexdigest()[:32]


def _path(key, spec) -> Path | None:
    d = cache_dir()
    return None if d is None else d / f"{key[0]}-{fingerprint(key, spec)}.npz"


def load(key, spec):
    """The cached ``(candidates, travel)`` of ``key``, or None."""
    path = _path(key, spec)
    if path is None:
        return None
    try:
        with np.load(path, allow_pickle=False) as z:
            cands = [TouchAction(name=str(n), kind=str(k), surface=str(s), positions=p,
                                 openings=o, quat=q)
                     for n, k, s, p, o, q in zip(z["name"], z["kind"], z["surface"],
                                                 z["positions"], z["openings"], z["quat"],
                                                 strict=True)]
            return cands, z["travel"].copy()
    except (OSError, KeyError, ValueError):
        return None


def store(key, spec, cands, travel) -> None:
    """Keep ``(cands, travel)`` of ``key`` on disk (atomically; a failure only warns)."""
    path = _path(key, spec)
    if path is None:
        return
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".{os.getpid()}.tmp.npz")
        np.savez(tmp, name=np.array([a.name for a in cands]),
                 kind=np.array([a.kind for a in cands]),
                 surface=np.array([a.surface for a in cands]),
                 positions=np.stack([a.positions for a in cands]),
                 openings=np.stack([a.openings for a in cands]),
                 quat=np.stack([a.quat for a in cands]), travel=travel)
        os.replace(tmp, path)       # atomic: concurrent workers never read half a file
    except OSError as err:
        warnings.warn(f"nbt_envs: could not cache the precompute in {path.parent}: {err}",
                      stacklevel=3)
