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
