"""Who may import whom (docs/architecture in README): checked on the source, not by convention."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SERVICES = ("render", "train", "infer")


def imported_modules(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
    return names


def test_shared_never_imports_services():
    offenders = [str(p.relative_to(ROOT)) for p in (ROOT / "shared").rglob("*.py")
                 if any(m == "services" or m.startswith("services.") for m in imported_modules(p))]
    assert offenders == []


@pytest.mark.parametrize("service", SERVICES)
def test_services_never_import_each_other(service):
    others = [s for s in SERVICES if s != service]
    offenders = []
    for path in (ROOT / "services" / service).rglob("*.py"):
        for module in imported_modules(path):
            if any(module == f"services.{o}" or module.startswith(f"services.{o}.") for o in others):
                offenders.append(f"{path.relative_to(ROOT)} imports {module}")
    assert offenders == []
