"""The package's shape: no import cycles, inference apart from the simulator, a thin env."""

import ast
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("nbt_envs", "baselines")


def _modules() -> dict[str, Path]:
    out = {}
    for pkg in PACKAGES:
        for f in sorted((ROOT / pkg).rglob("*.py")):
            parts = list(f.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(parts)] = f
    return out


MODULES = _modules()


def _imports(name: str) -> set[str]:
    """The package modules ``name`` imports (any depth in the file: lazy imports count).
    ``from a.b import c`` is an edge to ``a.b.c`` when that is a module, else to ``a.b``."""
    tree = ast.parse(MODULES[name].read_text())
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names if a.name in MODULES)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            subs = [f"{node.module}.{a.name}" for a in node.names]
            found = [s for s in subs if s in MODULES]
            out.update(found)
            if len(found) < len(subs) and node.module in MODULES:
                out.add(node.module)
    return out - {name}


GRAPH = {m: _imports(m) for m in MODULES}


def test_no_import_cycle_anywhere():
    state: dict[str, int] = {}
    path: list[str] = []

    def visit(m):
        state[m] = 1
        path.append(m)
        for n in sorted(GRAPH[m]):
            if state.get(n) == 1:
                raise AssertionError("import cycle: " + " -> ".join(path[path.index(n):] + [n]))
            if n not in state:
                visit(n)
        path.pop()
        state[m] = 2

    for m in sorted(GRAPH):
        if m not in state:
            visit(m)
    assert len(state) == len(MODULES) > 30


def _closure(m: str) -> set[str]:
    seen, todo = set(), [m]
    while todo:
        x = todo.pop()
        if x not in seen:
            seen.add(x)
            todo.extend(GRAPH[x])
    return seen - {m}


PLUMBING = {"nbt_envs._checks", "nbt_envs._jit"}
"""The package's helpers any folder may use (argument checks, the numba switch)."""
FOLDERS = {
    "nbt_envs.world": {"nbt_envs.world"},
    "nbt_envs.sim": {"nbt_envs.sim", "nbt_envs.world"},
    "nbt_envs.model": {"nbt_envs.model", "nbt_envs.world"},
}
"""What each folder's modules may reach (at any depth, besides the plumbing): the world's
description reaches nothing else; the simulator the world; the agent's model the world,
never the simulator, the envs, the package's root (which registers the envs) or Gymnasium."""


def _folder(m: str) -> str:
    return ".".join(m.split(".")[:2])


@pytest.mark.parametrize("module", sorted(m for m in MODULES if _folder(m) in FOLDERS))
def test_each_folder_reaches_only_what_it_may(module):
    allowed = FOLDERS[_folder(module)]
    reached = _closure(module)
    banned = {m for m in reached if m not in PLUMBING and _folder(m) not in allowed}
    assert not banned, f"{module} reaches {sorted(banned)}"
    for m in reached | {module}:
        tree = ast.parse(MODULES[m].read_text())
        names = {a.name.split(".")[0] for node in ast.walk(tree)
                 if isinstance(node, ast.Import) for a in node.names}
        names |= {node.module.split(".")[0] for node in ast.walk(tree)
                  if isinstance(node, ast.ImportFrom) and node.module}
        assert not names & {"gymnasium", "dm_env", "baselines"}, \
            f"{m} imports {sorted(names & {'gymnasium', 'dm_env', 'baselines'})}"


def test_the_folders_hold_every_module_of_their_side():
    # The modules of each side, by what they are: a model module moved back to the root
    # (or a simulator module into the model) fails here before it can leak.
    assert {m for m in MODULES if m.startswith("nbt_envs.") and _folder(m) == m
            and not m.split(".")[1].startswith("_")} == {
        "nbt_envs.world", "nbt_envs.sim", "nbt_envs.model", "nbt_envs.envs"}
    for side, members in {
            "nbt_envs.model": ("belief", "geometry", "sensing", "tables", "precompute",
                               "inference", "information", "sampled", "paths", "priors",
                               "candidates"),
            "nbt_envs.sim": ("touch", "drive"),
            "nbt_envs.world": ("scenes", "hand", "actions")}.items():
        assert {f"{side}.{m}" for m in members} <= set(MODULES), side


def test_nothing_under_the_model_takes_an_env():
    # The model is the agent's own: it is given a belief, a table, a configuration, never
    # the env it may run in.
    for name, f in MODULES.items():
        if _folder(name) != "nbt_envs.model":
            continue
        for node in ast.walk(ast.parse(f.read_text())):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                a = node.args
                args = [x.arg for x in (*a.posonlyargs, *a.args, *a.kwonlyargs)]
                assert "env" not in args, f"{name}.{node.name} takes an env"


def test_the_agents_need_no_job_and_the_package_no_agent():
    for name in MODULES:
        reached = _closure(name)
        if name.startswith("nbt_envs"):
            assert not {m for m in reached if m.startswith("baselines")}, name
        if name.startswith("baselines.agents"):
            jobs = {m for m in reached if m.startswith(("baselines.jobs", "baselines.cli"))}
            assert not jobs, f"{name} reaches {sorted(jobs)}"


def test_the_old_flat_paths_still_import_the_same_objects():
    import importlib
    import warnings

    from nbt_envs import _moved
    for old, homes in _moved.MOVED.items():
        assert old not in MODULES, old
        fresh = old not in sys.modules
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            mod = importlib.import_module(old)
            names = [n for n in dir(mod) if not n.startswith("_")]
        assert names, old
        for n in names:
            assert any(getattr(importlib.import_module(h), n, None) is getattr(mod, n)
                       for h in homes), (old, n)
        if fresh:
            assert any(issubclass(w.category, DeprecationWarning) and homes[0] in str(w.message)
                       for w in caught), old
    from baselines.nbt import NBTAgent

    from baselines.agents.nbt import NBTAgent as New
    assert NBTAgent is New
    with pytest.raises(AttributeError, match="nbt_envs.model.geometry"):
        _ = importlib.import_module("nbt_envs.geometry").no_such_name


def test_no_private_names_of_other_modules_are_used():
    # `from x import _y` across modules (kernels and tests aside) is a leak.
    for name, f in MODULES.items():
        for node in ast.walk(ast.parse(f.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module in MODULES \
                    and not node.module.startswith("nbt_envs.model._kernels"):
                private = [a.name for a in node.names if a.name.startswith("_")
                           and f"{node.module}.{a.name}" not in MODULES]
                assert not private, f"{name} imports {private} from {node.module}"


def test_env_modules_stay_short():
    for name, f in MODULES.items():
        if name.startswith("nbt_envs.envs"):
            n = len(f.read_text().splitlines())
            assert n <= 300, f"{name}: {n} lines"


def test_the_cache_fingerprint_covers_every_module_the_precompute_imports():
    # By path within the package: the installed copy (CI) or this tree.
    import nbt_envs
    from nbt_envs.model import _cache
    installed = Path(nbt_envs.__file__).resolve().parent
    files = {str(Path(p).resolve().relative_to(installed))
             for p in _cache.module_closure("nbt_envs.model.precompute")}
    want = {str(MODULES[m].relative_to(ROOT / "nbt_envs"))
            for m in _closure("nbt_envs.model.precompute") | {"nbt_envs.model.precompute"}}
    assert want <= files, want - files
    assert {"model/_kernels/__init__.py", "model/_kernels/update.py", "model/geometry.py",
            "model/sensing.py", "model/candidates.py", "world/hand.py"} <= files


def test_the_cache_reads_each_modules_package_imports_as_a_parse_does():
    # Oracle: the syntax tree (the cache reads the text with a regular expression, for a
    # first env's speed). Every module of both packages, nbt_envs imports only.
    from nbt_envs.model import _cache
    for name, f in MODULES.items():
        want = set()
        for node in ast.walk(ast.parse(f.read_text())):
            if isinstance(node, ast.Import):
                want.update(a.name for a in node.names if a.name.split(".")[0] == "nbt_envs")
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0 \
                    and node.module.split(".")[0] == "nbt_envs":
                want.add(node.module)
                want.update(f"{node.module}.{a.name}" for a in node.names
                            if f"{node.module}.{a.name}" in MODULES)
        assert _cache.package_imports(f) == want, name


SENSOR_PARAMETERS = {"alpha", "beta", "sigma_p", "sigma_n", "log_norm", "tactile_floor"}


def test_the_sensor_model_is_read_through_its_class_alone():
    # A new sensor rule (say, another false-positive model) is MeasurementModel's methods
    # and the tactile kernel: nothing else in the model or the agents reads its rates or
    # spreads. The world's SensorNoise (the simulator's side) is its own class.
    homes = {"nbt_envs.model.sensing", "nbt_envs.world.sensors"}
    for name, f in MODULES.items():
        if name in homes or not name.startswith(("nbt_envs.model", "baselines.agents")):
            continue
        for node in ast.walk(ast.parse(f.read_text())):
            if isinstance(node, ast.Attribute) and node.attr in SENSOR_PARAMETERS:
                raise AssertionError(f"{name}:{node.lineno} reads .{node.attr}")


def test_modules_and_functions_stay_readable():
    # The layout's size limits: no module over 500 lines, no function over 80.
    for name, f in MODULES.items():
        text = f.read_text()
        assert len(text.splitlines()) < 500, f"{name}: {len(text.splitlines())} lines"
        for node in ast.walk(ast.parse(text)):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                n = node.end_lineno - node.lineno + 1
                assert n <= 80, f"{name}.{node.name}: {n} lines"
