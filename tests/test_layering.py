"""The packages import only those to their left (gaits -> simkit -> storage -> optimize), no
module imports itself through others (packages' __init__ included), and project imports sit at
the module top unless a comment says what deferring one saves."""
import ast
import re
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


NOT_YET = ()                      # files whose deferred imports are not yet checked
WHY = re.compile(r"import cost|\(lazy|\d\s*(ms|s)\b", re.IGNORECASE)


def deferred_imports():
    """(file:line, statement, its reason or "") of each import of a project module inside a
    function. The reason is a comment on the statement or on the lines right above the run of
    import statements it belongs to."""
    out = []
    for p in ORDER:
        for f in sorted((ROOT / p).rglob("*.py")):
            name = str(f.relative_to(ROOT))
            if name.startswith(NOT_YET):
                continue
            src = f.read_text()
            lines = src.splitlines()
            for fn in ast.walk(ast.parse(src, filename=name)):
                if isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
                    out += [(f"{name}:{node.lineno}", lines[node.lineno - 1].strip(), why)
                            for node, why in _runs(fn, lines)]
    return out


def _runs(fn, lines):
    """(import node, reason) of the project imports in fn's bodies, by runs of imports."""
    for holder in ast.walk(fn):
        for field in ("body", "orelse", "finalbody"):
            stmts = getattr(holder, field, None)
            if not isinstance(stmts, list):
                continue
            run = []
            for s in stmts + [None]:
                if isinstance(s, (ast.Import, ast.ImportFrom)):
                    run.append(s)
                    continue
                if run:
                    above, k = [], run[0].lineno - 2
                    while k >= 0 and lines[k].strip().startswith("#"):
                        above.append(lines[k])
                        k -= 1
                    for node in run:
                        if _project(node):
                            said = " ".join(above + lines[node.lineno - 1:node.end_lineno])
                            yield node, said if WHY.search(said) else ""
                run = []


def _project(node) -> bool:
    if isinstance(node, ast.Import):
        return any(a.name.split(".")[0] in ORDER for a in node.names)
    return node.level == 0 and (node.module or "").split(".")[0] in ORDER


def test_project_imports_sit_at_the_module_top_unless_a_comment_says_why():
    """An import inside a function hides a module's dependencies and pays a lookup per call, so
    project imports sit at the top unless a comment on the import (or right above its run of
    imports) names what the deferral saves: its import cost, measured ("import cost: h5py,
    0.1 s", "Numba (~0.5 s)"), or "(lazy: ...)" with the reason. A cycle is no reason:
    test_no_import_cycles_between_modules counts deferred imports too."""
    found = deferred_imports()
    assert found, "the scan finds the commented deferrals (storage.analysis, the commands)"
    assert [f"{at}: {text}" for at, text, why in found if not why] == []


def test_the_deferred_import_scan_reads_comments_on_and_above_the_import():
    src = ("def f():\n    # import cost: h5py, 0.1 s\n    import numpy\n    from storage import reader\n"
           "    x = 1\n    from storage import writer\n"
           "def g():\n    from simkit import muscle   # Numba (~0.5 s) only here\n")
    fns = [n for n in ast.parse(src).body]
    got = [(node.lineno, bool(why)) for fn in fns for node, why in _runs(fn, src.splitlines())]
    assert got == [(4, True), (6, False), (8, True)]
