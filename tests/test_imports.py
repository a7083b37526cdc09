"""The import rules of docs/architecture.md, checked on the source with `ast`.

- `sitl` never imports `groundstation`; `mocap` imports neither.
- The flight path (every `groundstation` module but the simulation commands: groundstation/sim,
  groundstation/bench, the Monte-Carlo sweep, and the CLI's dispatch to them) loads from `sitl`
  only sitl.kernels, sitl.model, sitl.config (and its loader sitl.typed_config), sitl.paths and
  sitl.protocol, also through other
  modules and function-local imports.
- No module imports another module's private (``_name``) names (tests included).
- No import cycles, counting function-local imports (so none can hide one).
"""

from __future__ import annotations

import ast
from pathlib import Path

from tests.support import REPO

PACKAGES = ("groundstation", "mocap", "sitl")
SIMULATION = ("groundstation.sim", "groundstation.bench", "groundstation.analysis.montecarlo")
FLIGHT_MAY_LOAD = (
    "sitl.kernels",
    "sitl.model",
    "sitl.config",
    "sitl.typed_config",
    "sitl.paths",
    "sitl.protocol",
)


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(REPO).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _sources(*roots: str) -> dict[str, Path]:
    out = {}
    for root in roots:
        for path in sorted((REPO / root).rglob("*.py")):
            out[_module_name(path)] = path
    return out


MODULES = _sources(*PACKAGES)


def _within(name: str, prefixes: tuple[str, ...]) -> bool:
    return any(name == p or name.startswith(p + ".") for p in prefixes)


def _imports(name: str, path: Path) -> list[tuple[str, str | None, int]]:
    """(module, imported name or None, line) of every import in the file, at any depth."""
    tree = ast.parse(path.read_text(), str(path))
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(a.name, None, node.lineno) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                up = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*up, base] if base else up)
            for a in node.names:
                sub = f"{base}.{a.name}"
                if sub in MODULES:
                    out.append((sub, None, node.lineno))
                else:
                    out.append((base, a.name, node.lineno))
    return out


def _edges(name: str) -> set[str]:
    """The project modules `name` imports."""
    found = set()
    for mod, _, _ in _imports(name, MODULES[name]):
        while mod and mod not in MODULES:
            mod = mod.rpartition(".")[0]
        if mod and mod != name and MODULES[mod].name != "__init__.py":
            found.add(mod)
    return found


GRAPH = {name: _edges(name) for name in MODULES}


def test_sitl_never_imports_groundstation_and_mocap_neither():
    bad = []
    for name in MODULES:
        top = name.split(".")[0]
        forbidden = {"sitl": ("groundstation",), "mocap": ("groundstation", "sitl")}
        for target in GRAPH[name]:
            if _within(target, forbidden.get(top, ())):
                bad.append(f"{name} imports {target}")
    assert bad == [], "\n".join(bad)


def test_the_flight_path_loads_from_sitl_only_the_kernels_model_config_paths_and_protocol():
    flight = [n for n in MODULES if _within(n, ("groundstation",)) and not _within(n, SIMULATION)]
    bad = []
    for start in flight:
        seen, todo = {start}, [start]
        while todo:
            here = todo.pop()
            for target in GRAPH[here]:
                if target in seen or (_within(target, SIMULATION) and here == "groundstation.cli"):
                    continue  # the CLI's dispatch to the simulation commands
                seen.add(target)
                todo.append(target)
                if _within(target, ("sitl",)) and not _within(target, FLIGHT_MAY_LOAD):
                    bad.append(f"{start} loads {target} (through {here})")
    assert bad == [], "\n".join(bad)


def test_no_module_imports_another_modules_private_names():
    bad = []
    for name, path in {**MODULES, **_sources("tests")}.items():
        for mod, imported, line in _imports(name, path):
            if imported is not None and imported.startswith("_") and mod != name:
                bad.append(f"{path.relative_to(REPO)}:{line}: {imported} from {mod}")
    assert bad == [], "\n".join(bad)


def test_no_import_cycles():
    """Tarjan's strongly connected components of the module graph (every import counted)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    cycles = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in GRAPH[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            part = []
            while True:
                w = stack.pop()
                part.append(w)
                if w == v:
                    break
            if len(part) > 1:
                cycles.append(sorted(part))

    for v in sorted(GRAPH):
        if v not in index:
            visit(v)
    assert cycles == [], cycles


def test_the_rules_see_imports():
    """The walk finds real edges (a check that finds nothing checks nothing)."""
    assert "sitl.model.elastic" in GRAPH["sitl.world.elastic_world"]
    assert "groundstation.loop" in GRAPH["groundstation.pipeline"]
    assert any(_within(t, ("sitl.world",)) for t in GRAPH["groundstation.sim.rigid"])
