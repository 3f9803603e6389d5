"""The packages import only those to their left: gaits -> simkit -> storage -> optimize."""
import ast
from pathlib import Path

import pytest

ORDER = ["gaits", "simkit", "storage", "optimize"]
ROOT = Path(__file__).resolve().parents[1]


def imported_packages(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(a.name.split(".")[0] for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module.split(".")[0])
    return names & set(ORDER)


@pytest.mark.parametrize("package", ORDER)
def test_package_imports_only_packages_to_its_left(package):
    allowed = set(ORDER[:ORDER.index(package) + 1])
    files = sorted((ROOT / package).rglob("*.py"))
    assert files
    bad = {str(f.relative_to(ROOT)): sorted(imported_packages(f) - allowed) for f in files}
    assert {f: b for f, b in bad.items() if b} == {}


def module_name(path: Path) -> str:
    """simkit/control/fsm.py -> simkit.control.fsm; a package's __init__.py -> the package."""
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def ancestors(module: str) -> list[str]:
    """optimize.drivers.base -> [optimize, optimize.drivers]: the packages importing it runs."""
    parts = module.split(".")
    return [".".join(parts[:i]) for i in range(1, len(parts))]


def module_graph() -> dict[str, set[str]]:
    """Module -> the project modules it imports (at the top or inside functions). A package is a
    module too (its `__init__.py`), and importing a.b.c imports a and a.b first, so each import
    counts for the packages above its target as well, except those the importer sits in (they
    are already being imported when its code runs)."""
    files = {module_name(f): f for p in ORDER for f in (ROOT / p).rglob("*.py")}
    graph = {}
    for name, f in files.items():
        inside = set(ancestors(name)) | ({name} if f.name == "__init__.py" else set())
        out = set()

        def imports(target):
            out.update(m for m in ancestors(target) + [target] if m in files and m not in inside)

        for node in ast.walk(ast.parse(f.read_text(), filename=str(f))):
            if isinstance(node, ast.Import):
                for a in node.names:
                    imports(a.name)
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                imports(node.module)
                for a in node.names:                       # `from pkg import module`
                    if f"{node.module}.{a.name}" in files:
                        imports(f"{node.module}.{a.name}")
        out.discard(name)
        graph[name] = out
    return graph


def test_the_graph_sees_packages():
    """An import through a package's __init__ is an edge, and a module's own packages are none."""
    graph = module_graph()
    assert "optimize.drivers" in graph["optimize.experiment"]             # its __init__
    assert "optimize.drivers.base" in graph["optimize.drivers"]
    assert "optimize.drivers" not in graph["optimize.drivers.cma_es"]
    assert "simkit.control.fsm" in graph["simkit.control"]


def test_no_import_cycles_between_modules():
    graph, state, cycles = module_graph(), {}, []

    def visit(u, path):
        state[u] = "open"
        for v in sorted(graph[u]):
            if state.get(v) == "open":
                cycles.append(path[path.index(v):] + [u, v] if v in path else [u, v])
            elif v not in state:
                visit(v, path + [u])
        state[u] = "done"

    for module in sorted(graph):
        if module not in state:
            visit(module, [])
    assert cycles == []


def test_the_benchmark_tools_stay_out_of_the_library():
    """optimize/bench (MuJoCo peer, overhead, scenario batching, run-file sizes) is imported only
    by the `bench` command and by itself: no library module depends on a benchmark."""
    users = {m for m, deps in module_graph().items() if any(d.startswith("optimize.bench") for d in deps)}
    assert users and all(m.startswith("optimize.bench.") or m == "optimize.commands.bench" for m in users), users
