"""The modules' old paths, from before the package had folders (0.1's flat layout).

``import nbt_envs.geometry`` and ``from baselines.nbt import NBTAgent`` keep working: each
old path is a module that reads its names from the modules they moved to (the same
objects, so pickles and ``isinstance`` agree) and warns once, with a
:class:`DeprecationWarning` naming the new path.
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.machinery
import sys
import types
import warnings

MOVED: dict[str, tuple[str, ...]] = {
    **{f"nbt_envs.{m}": (f"nbt_envs.world.{m}",) for m in ("scenes", "actions")},
    "nbt_envs.hand": ("nbt_envs.world.hand", "nbt_envs.sim.drive"),
    "nbt_envs.touch": ("nbt_envs.sim.touch",),
    "nbt_envs.sensing": ("nbt_envs.model.sensing", "nbt_envs.world.sensors"),
    **{f"nbt_envs.{m}": (f"nbt_envs.model.{m}",) for m in (
        "geometry", "tables", "precompute", "belief", "inference", "information",
        "sampled", "paths", "priors", "candidates", "ondemand")},
    **{f"nbt_envs.{m}": (f"nbt_envs.envs.{m}",) for m in ("task", "suite", "wrappers",
                                                          "metrics")},
    **{f"baselines.{m}": (f"baselines.agents.{m}",) for m in ("nbt", "planning", "simple",
                                                             "context")},
    "baselines.rl": ("baselines.agents.learned", "baselines.jobs.train"),
    **{f"baselines.{m}": (f"baselines.jobs.{m}",) for m in (
        "compare", "evaluate", "sweep", "cluster", "diagnose", "calibration", "bench",
        "figures", "aggregate")},
}
"""Old path -> the modules its names now live in (searched in this order)."""


class _OldPath(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    """Finds an old path under one package and loads it as a forwarding module."""

    def __init__(self, package: str):
        self.package = package

    def find_spec(self, fullname, path=None, target=None):
        if fullname in MOVED and fullname.split(".")[0] == self.package:
            return importlib.machinery.ModuleSpec(fullname, self, is_package=False)
        return None

    def create_module(self, spec):
        return None

    def exec_module(self, module: types.ModuleType) -> None:
        targets = MOVED[module.__name__]
        warnings.warn(f"{module.__name__} moved to {' and '.join(targets)}; the old path "
                      "will be removed in nbt-envs 0.3", DeprecationWarning, stacklevel=2)
        homes = [importlib.import_module(t) for t in targets]

        def __getattr__(name: str):
            for home in homes:
                if hasattr(home, name):
                    return getattr(home, name)
            raise AttributeError(f"module {module.__name__!r} (now {' and '.join(targets)}) "
                                 f"has no attribute {name!r}")

        def __dir__():
            return sorted({n for home in homes for n in dir(home)})

        module.__getattr__ = __getattr__
        module.__dir__ = __dir__
        module.__doc__ = f"Moved to {' and '.join(targets)} (the old path, kept working)."


def install(package: str) -> None:
    """Let ``package``'s old module paths import (once per package and process)."""
    if not any(isinstance(f, _OldPath) and f.package == package for f in sys.meta_path):
        sys.meta_path.append(_OldPath(package))
