"""Who may import whom (docs/architecture in README): checked on the source, not by convention."""

from __future__ import annotations

import ast
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SERVICES = ("render", "train", "infer", "replay")
#: Command-line libraries belong to services/. tqdm is not one of them here: the training loop's and the
#: evaluation's progress bars are features of the library (shared/train/loop.py, shared/evaluation/evaluate.py).
CLI_LIBRARIES = ("typer", "rich", "click")


def _package(path: Path) -> list[str]:
    parts = ["fsnet", *path.relative_to(ROOT).with_suffix("").parts]  # installed as fsnet.<folder> (setup.py)
    return parts[:-1]  # a module's package; for __init__.py, the package itself


def imports(path: Path) -> list[tuple[str, bool]]:
    """(module, inside a function) for every import of ``path``, relative ones resolved. ``from a import b``
    counts ``a`` and ``a.b``, since ``b`` may be a module."""
    found: list[tuple[str, bool]] = []

    def visit(node: ast.AST, in_function: bool) -> None:
        if isinstance(node, ast.Import):
            found.extend((alias.name, in_function) for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = _package(path)[:len(_package(path)) - node.level + 1] if node.level else []
            module = ".".join([*base, *([node.module] if node.module else [])])
            found.extend([(module, in_function), *((f"{module}.{a.name}", in_function) for a in node.names)])
        in_function = in_function or isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef | ast.Lambda)
        for child in ast.iter_child_nodes(node):
            visit(child, in_function)

    visit(ast.parse(path.read_text(), filename=str(path)), False)
    return found


def imported_modules(path: Path) -> set[str]:
    return {module for module, _ in imports(path)}


def within(module: str, *packages: str) -> bool:
    return any(module == p or module.startswith(f"{p}.") for p in packages)


def offenders(folder: str, *forbidden: str) -> list[str]:
    return [f"{p.relative_to(ROOT)} imports {m}" for p in sorted((ROOT / folder).rglob("*.py"))
            for m in sorted(imported_modules(p)) if within(m, *forbidden)]


def project(*folders: str) -> tuple[str, ...]:
    return tuple(f"fsnet.{f}" for f in folders)


def test_shared_never_imports_services_or_tools():
    assert offenders("shared", *project("services", "tools")) == []


def test_shared_never_imports_a_cli_library():
    assert offenders("shared", *CLI_LIBRARIES) == []


def test_tools_never_import_services():
    assert offenders("tools", *project("services")) == []


def test_services_load_tools_only_inside_cli_commands():
    """The `fsnet` command registers `fsnet bench` and `fsnet experiment`; nothing else of a service needs a tool,
    and `fsnet --help` or a serving process never loads one."""
    bad = [f"{p.relative_to(ROOT)} imports {m}" for p in sorted((ROOT / "services").rglob("*.py"))
           for m, in_function in imports(p)
           if within(m, *project("tools")) and not (p.name == "cli.py" and in_function)]
    assert bad == []


def subpackage_graph() -> dict[str, set[str]]:
    """Subpackage (or top-level module) of shared -> those it imports, from every module's source."""
    graph: dict[str, set[str]] = {}
    for path in (ROOT / "shared").rglob("*.py"):
        parts = path.relative_to(ROOT / "shared").with_suffix("").parts
        if parts == ("__init__",):
            continue
        imported = {m.split(".")[2] for m in imported_modules(path)
                    if within(m, "fsnet.shared") and m != "fsnet.shared"}
        graph.setdefault(parts[0], set()).update(imported - {parts[0]})
    return graph


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One cycle of ``graph`` as [a, b, ..., a], or None (depth-first search)."""
    done: set[str] = set()

    def search(node: str, path: list[str]) -> list[str] | None:
        if node in path:
            return path[path.index(node):] + [node]
        if node in done:
            return None
        for successor in sorted(graph.get(node, ())):
            if cycle := search(successor, [*path, node]):
                return cycle
        done.add(node)
        return None

    return next((c for node in sorted(graph) if (c := search(node, []))), None)


def test_the_cycle_finder_finds_cycles():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"b"}}) == ["b", "c", "b"]
    assert find_cycle({"a": {"b", "c"}, "b": {"c"}, "c": set()}) is None


def test_no_import_cycle_between_shareds_subpackages():
    graph = subpackage_graph()
    assert "inference" in graph["evaluation"]  # the graph sees real imports (evaluation/run.py)
    cycle = find_cycle(graph)
    assert cycle is None, "import cycle: " + " -> ".join(f"fsnet.shared.{c}" for c in cycle)


@pytest.mark.parametrize("service", SERVICES)
def test_services_never_import_each_other(service):
    assert offenders(f"services/{service}", *project(*(f"services.{o}" for o in SERVICES if o != service))) == []


def test_every_import_of_the_project_goes_through_the_fsnet_namespace():
    """A bare ``shared.x`` would load a second copy of a module beside ``fsnet.shared.x`` (two classes of one name)."""
    bare = [f"{p.relative_to(ROOT)} imports {m}" for folder in ("shared", "services", "tools", "tests")
            for p in sorted((ROOT / folder).rglob("*.py")) for m in sorted(imported_modules(p))
            if within(m, "shared", "services", "tools")]
    assert bare == []


def test_the_installation_exposes_fsnet_only(tmp_path):
    """Outside the repository (no folder named shared on the path) only the fsnet namespace is importable."""
    probe = ("import importlib.util as u; import fsnet.shared, fsnet.services.cli, fsnet.tools.bench; "
             "print([u.find_spec(n) is None for n in ('shared', 'services', 'tools')])")
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    out = subprocess.run([sys.executable, "-c", probe], cwd=tmp_path, env=env,
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[True, True, True]"
