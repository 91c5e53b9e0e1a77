"""The disk cache of the inference tables (candidates and first-contact travel).

A configuration's tables take seconds to compute and never change, so they are kept in
``~/.cache/nbt_envs`` (or ``$NBT_ENVS_CACHE``; ``off`` disables it) between processes,
one ``.npz`` per configuration, at most ``$NBT_ENVS_CACHE_MAX_MB`` (1024) megabytes in
all (the least recently used go first). A file that cannot be read or does not fit its
configuration is a miss: one warning, recompute, replace. The file name (and the file)
carry a fingerprint of everything the tables depend on: the configuration, the task's
spec, its MJCF and the package's, the source of every module the precompute imports
(found by walking the imports of :mod:`nbt_envs.model.precompute`, so a new module is never
missed), and the versions of numpy and MuJoCo.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import inspect
import math
import os
import re
import stat
import sys
import tempfile
import time
import warnings
from pathlib import Path

import mujoco
import numpy as np

from nbt_envs.world.actions import TouchAction

_PACKAGE = Path(__file__).resolve().parents[1]


def cache_dir() -> Path | None:
    """Where the precompute is kept between processes: ``$NBT_ENVS_CACHE`` (``off``, in
    any case, to disable; a leading ``~`` is the home folder), else
    ``~/.cache/nbt_envs``."""
    env = os.environ.get("NBT_ENVS_CACHE")
    if env is not None and env.strip().lower() == "off":
        return None
    return Path(env).expanduser() if env else Path.home() / ".cache" / "nbt_envs"


def _module_file(name: str) -> Path | None:
    parts = name.split(".")[1:]
    base = _PACKAGE.joinpath(*parts)
    for f in (base.with_suffix(".py"), base / "__init__.py"):
        if f.is_file():
            return f
    return None


_FROM = re.compile(r"^[ \t]*from[ \t]+(nbt_envs(?:\.\w+)*)[ \t]+import[ \t]+(\([^)]*\)|[^\n]*)",
                   re.MULTILINE)
_IMPORT = re.compile(r"^[ \t]*import[ \t]+([^\n]*)", re.MULTILINE)


def package_imports(path: Path) -> set[str]:
    """The ``nbt_envs`` modules a source file imports (absolute imports, any depth),
    read from its text line by line (a regular expression, not a parse: a first env
    pays for this once per process). An import statement inside a string counts too,
    which can only add a file to the fingerprint."""
    text = path.read_text()
    out = set()
    for module, names in _FROM.findall(text):
        out.add(module)
        for item in names.strip("()").replace("\\", " ").split(","):
            name = item.split("#")[0].split()
            if name and _module_file(f"{module}.{name[0]}") is not None:
                out.add(f"{module}.{name[0]}")
    for names in _IMPORT.findall(text):
        for item in names.split("#")[0].split(","):
            name = item.split()
            if name and name[0].split(".")[0] == "nbt_envs":
                out.add(name[0])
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
    files = sorted((_PACKAGE / "xml").glob("**/*.xml"))
    files += list(module_closure("nbt_envs.model.precompute"))
    files += [Path(p) for p in spec.scene_files()]
    source = inspect.getsourcefile(spec.paper_actions)
    if source is not None:
        files.append(Path(source))
    for f in files:
        h.update(f.read_bytes())
    h.update(f"{np.__version__} {mujoco.__version__}".encode())
    return h.hexdigest()[:32]


MAX_MB_DEFAULT = 1024
"""Default size cap (MB) of the cache directory (``$NBT_ENVS_CACHE_MAX_MB`` sets it)."""
STALE_TMP_S = 600
"""A temporary file older than this (s) was left by a writer that died: removed."""


def _path(key, spec) -> Path | None:
    d = cache_dir()
    return None if d is None else d / f"{key[0]}-{fingerprint(key, spec)}.npz"


def has(key, spec) -> bool:
    """Whether the cache holds a file for ``key`` (it may still fail :func:`load`'s
    checks, and is then recomputed)."""
    path = _path(key, spec)
    return path is not None and path.is_file()


def _miss(path: Path, why: str) -> None:
    warnings.warn(f"nbt_envs: ignoring the cache file {path} ({why}); recomputing and "
                  "replacing it", stacklevel=4)


def load(key, spec, check=None):
    """The cached ``(candidates, travel, extent, reading)`` of ``key``, or None.

    Whatever is wrong with the file (not a regular file, unreadable, truncated, another
    fingerprint inside, wrong dtypes, shapes or values, or ``check(cands, travel, extent,
    reading)``
    raising ``ValueError``) makes it a miss with one warning naming the file. Nothing
    blocks: a FIFO or a device at the path is never opened.
    """
    path = _path(key, spec)
    if path is None:
        return None
    try:
        st = os.stat(path)
    except OSError:
        return None                              # not cached yet
    if not stat.S_ISREG(st.st_mode):
        _miss(path, "not a regular file")
        return None
    try:
        with open(path, "rb") as f, np.load(f, allow_pickle=False) as z:
            if str(z["fingerprint"]) != path.stem.split("-", 1)[1]:
                raise ValueError("its fingerprint is another configuration's")
            travel, extent, reading = z["travel"], z["extent"], z["reading"]
            if travel.dtype != np.int16 or travel.ndim != 1:
                raise ValueError(f"travel has dtype {travel.dtype} and {travel.ndim} dims")
            if reading.dtype != np.uint8 or reading.shape != travel.shape:
                raise ValueError(f"reading has dtype {reading.dtype} and shape "
                                 f"{reading.shape}")
            if extent.dtype != np.int64 or extent.ndim != 2 or np.any(extent < 0):
                raise ValueError(f"extent has dtype {extent.dtype} and {extent.ndim} dims")
            cols = {k: z[k] for k in ("name", "kind", "surface", "positions", "openings",
                                      "quat")}
            if any(len(v) != extent.shape[0] for v in cols.values()):
                raise ValueError("its arrays have different numbers of candidates")
            for k in ("positions", "openings", "quat"):
                if cols[k].dtype != np.float64 or not np.all(np.isfinite(cols[k])):
                    raise ValueError(f"{k} is not finite float64")
            cands = [TouchAction(name=str(n), kind=str(k), surface=str(s), positions=p,
                                 openings=o, quat=q)
                     for n, k, s, p, o, q in zip(cols["name"], cols["kind"], cols["surface"],
                                                 cols["positions"], cols["openings"],
                                                 cols["quat"], strict=True)]
            travel, extent, reading = travel.copy(), extent.copy(), reading.copy()
        if check is not None:
            check(cands, travel, extent, reading)
    except Exception as err:   # any failure of a cache read is a miss
        _miss(path, f"{type(err).__name__}: {err}")
        return None
    try:
        os.utime(path)                            # recently used: evicted last
    except OSError:
        pass
    return cands, travel, extent, reading


def store(key, spec, cands, travel, extent, reading) -> None:
    """Keep ``(cands, travel, extent, reading)`` of ``key`` on disk: written to a temporary
    file of its own (unique per writer, thread or process) and renamed into place, so a
    reader never sees half a file; then the directory is pruned to its size cap. A failure
    only warns."""
    path = _path(key, spec)
    if path is None:
        return
    tmp = None
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}.", suffix=".tmp")
        with os.fdopen(fd, "wb") as f:
            np.savez(f, fingerprint=np.array(path.stem.split("-", 1)[1]),
                     name=np.array([a.name for a in cands]),
                     kind=np.array([a.kind for a in cands]),
                     surface=np.array([a.surface for a in cands]),
                     positions=np.stack([a.positions for a in cands]),
                     openings=np.stack([a.openings for a in cands]),
                     quat=np.stack([a.quat for a in cands]), travel=travel,
                     extent=np.asarray(extent, dtype=np.int64),
                     reading=np.asarray(reading, dtype=np.uint8))
        os.replace(tmp, path)
        tmp = None
        prune(path.parent)
        _say_stored(spec, path)
    except OSError as err:
        warnings.warn(f"nbt_envs: could not cache the precompute in {path.parent}: {err}",
                      stacklevel=3)
    finally:
        if tmp is not None:
            with contextlib.suppress(OSError):
                os.unlink(tmp)


def contents(directory: Path | None = None) -> list[dict]:
    """The cache's files, newest first: ``{"file", "mb", "modified"}`` each (``[]`` for
    no directory or none there)."""
    directory = cache_dir() if directory is None else directory
    if directory is None or not directory.is_dir():
        return []
    rows = []
    for f in directory.glob("*.npz"):
        with contextlib.suppress(OSError):
            st = f.stat()
            rows.append({"file": f.name, "mb": st.st_size / 1e6, "modified": st.st_mtime})
    return sorted(rows, key=lambda r: -r["modified"])


def clear(directory: Path) -> list[dict]:
    """Remove every file of the cache in ``directory``; returns their :func:`contents`
    rows."""
    rows = contents(directory)
    for r in rows:
        (directory / r["file"]).unlink(missing_ok=True)
    return rows


def describe_cap() -> str:
    """The size cap in words: ``cap 1,024 MB``, or ``no cap``."""
    cap = max_bytes()
    return "no cap" if cap == sys.maxsize else f"cap {cap / 1e6:,.0f} MB"


def _say_stored(spec, path: Path) -> None:
    # One line where someone watches (a terminal): what was kept, where, and how full
    # the cache is against its cap. Silent in pipes, logs and tests.
    if not (hasattr(sys.stderr, "isatty") and sys.stderr.isatty()):
        return
    total = sum(r["mb"] for r in contents(path.parent))
    cap_text = describe_cap()
    print(f"nbt_envs: kept {spec.env_id}'s precompute ({path.stat().st_size / 1e6:.1f} MB) in "
          f"{path.parent}: {total:.0f} MB there ({cap_text}; NBT_ENVS_CACHE=off disables, "
          "nbt-bench cache lists)", file=sys.stderr)


def max_bytes() -> int:
    """The size cap of the cache directory: ``$NBT_ENVS_CACHE_MAX_MB`` (default
    :data:`MAX_MB_DEFAULT`) megabytes; ``inf`` for no cap."""
    text = os.environ.get("NBT_ENVS_CACHE_MAX_MB", str(MAX_MB_DEFAULT))
    try:
        mb = float(text)
    except ValueError:
        mb = float("nan")
    if mb == math.inf:
        return sys.maxsize
    if not mb > 0:
        warnings.warn(f"nbt_envs: NBT_ENVS_CACHE_MAX_MB must be a positive number, got "
                      f"{text!r}; using {MAX_MB_DEFAULT}", stacklevel=3)
        mb = MAX_MB_DEFAULT
    return int(mb * 1e6)


def prune(directory: Path) -> None:
    """Remove the least recently used cache files until the directory is under its cap
    (:func:`max_bytes`; the newest file always stays), and stale temporary files."""
    now = time.time()
    files = []
    for f in directory.iterdir():
        try:
            st = f.stat()
        except OSError:
            continue
        if f.name.endswith(".tmp") and now - st.st_mtime > STALE_TMP_S:
            with contextlib.suppress(OSError):
                f.unlink()
        elif f.suffix == ".npz" and stat.S_ISREG(st.st_mode):
            files.append((st.st_mtime, st.st_size, f))
    files.sort(reverse=True)
    total, cap = 0, max_bytes()
    for i, (_, size, f) in enumerate(files):
        total += size
        if total > cap and i > 0:
            with contextlib.suppress(OSError):
                f.unlink()
