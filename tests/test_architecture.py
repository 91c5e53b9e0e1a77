"""The package's shape: no import cycles, inference apart from the simulator, a thin env."""

import ast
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


@pytest.mark.parametrize("module", ["nbt_envs.belief", "nbt_envs.information",
                                    "nbt_envs.geometry", "nbt_envs.sensing",
                                    "nbt_envs.inference", "nbt_envs.sampled",
                                    "nbt_envs.tables", "nbt_envs.paths"])
def test_the_inference_side_never_reaches_the_simulator_or_gymnasium(module):
    reached = _closure(module)
    banned = {m for m in reached if m.startswith("nbt_envs.envs") or m in (
        "nbt_envs.touch", "nbt_envs.scenes", "nbt_envs.task", "nbt_envs",
        "nbt_envs.precompute")}
    assert not banned, f"{module} reaches {sorted(banned)}"
    for m in reached | {module}:
        tree = ast.parse(MODULES[m].read_text())
        names = {a.name.split(".")[0] for node in ast.walk(tree)
                 if isinstance(node, ast.Import) for a in node.names}
        names |= {node.module.split(".")[0] for node in ast.walk(tree)
                  if isinstance(node, ast.ImportFrom) and node.module}
        assert "gymnasium" not in names, f"{m} imports gymnasium"


def test_no_private_names_of_other_modules_are_used():
    # `from x import _y` across modules (kernels and tests aside) is a leak.
    for name, f in MODULES.items():
        for node in ast.walk(ast.parse(f.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module in MODULES \
                    and node.module != "nbt_envs._kernels":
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
    from nbt_envs import _cache
    installed = Path(nbt_envs.__file__).resolve().parent
    files = {str(Path(p).resolve().relative_to(installed))
             for p in _cache.module_closure("nbt_envs.precompute")}
    want = {str(MODULES[m].relative_to(ROOT / "nbt_envs"))
            for m in _closure("nbt_envs.precompute") | {"nbt_envs.precompute"}}
    assert want <= files, want - files
    assert {"_kernels.py", "geometry.py", "sensing.py", "candidates.py"} <= files


def test_the_cache_reads_each_modules_package_imports_as_a_parse_does():
    # Oracle: the syntax tree (the cache reads the text with a regular expression, for a
    # first env's speed). Every module of both packages, nbt_envs imports only.
    from nbt_envs import _cache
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
