"""The rules of docs/architecture.md, checked on the source.

Imports go one way, without cycles, and no module uses a private name of another package.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGE = ROOT / "handpin"

# what a stage may import (besides the shared top-level modules in SHARED); cli may import anything
ALLOWED = {
    "ik": {"ik"},
    "vision": {"vision", "io"},
    "io": {"io"},
    "viz": {"viz"},
    "synthetic": {"synthetic", "vision", "io", "ik", "tracker", "registration", "filters", "hold"},
}
SHARED = {"model", "shape", "exceptions", "checks", "types", "minimize"}


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _imports(path: Path, module_level_only: bool) -> list[tuple[str, list[str]]]:
    """(imported module, imported names) of a file's absolute handpin imports; TYPE_CHECKING blocks left out.

    ``module_level_only``: only what runs on import (not the lazy imports inside functions).
    """
    found: list[tuple[str, list[str]]] = []

    def visit(node: ast.AST) -> None:
        if isinstance(node, ast.Import):
            found.extend((alias.name, []) for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.append((node.module, [alias.name for alias in node.names]))
        elif isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            for child in node.orelse:
                visit(child)
        elif module_level_only and isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)):
            return
        else:
            for child in ast.iter_child_nodes(node):
                visit(child)

    visit(ast.parse(path.read_text()))
    return [(name, names) for name, names in found if name == "handpin" or name.startswith("handpin.")]


MODULES = {_module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def _stage(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else ""


def test_the_package_has_the_stages_of_the_data_flow() -> None:
    for stage in ("ik", "vision", "io", "viz", "synthetic", "cli"):
        assert (PACKAGE / stage / "__init__.py").is_file(), stage


@pytest.mark.parametrize("module", sorted(MODULES))
def test_no_private_names_across_packages(module: str) -> None:
    package = module.rsplit(".", 1)[0] if not MODULES[module].name == "__init__.py" else module
    for target, names in _imports(MODULES[module], module_level_only=False):
        target_package = target.rsplit(".", 1)[0]
        if target.rsplit(".", 1)[-1].startswith("_") and target_package != package:
            pytest.fail(f"{module} imports the private module {target}")
        if target_package != package and target != package:
            private = [n for n in names if n.startswith("_") and n != "__version__"]
            assert not private, f"{module} imports private names {private} from {target}"


@pytest.mark.parametrize("path", sorted((ROOT / "benchmarks").glob("*.py")), ids=lambda p: p.name)
def test_the_benchmarks_use_public_names_only(path: Path) -> None:
    for target, names in _imports(path, module_level_only=False):
        private = [part for part in target.split(".") if part.startswith("_")]
        private += [n for n in names if n.startswith("_")]
        assert not private, f"benchmarks/{path.name} imports private {private} from {target}"


@pytest.mark.parametrize("module", sorted(MODULES))
def test_stages_import_only_what_the_data_flow_allows(module: str) -> None:
    stage = _stage(module)
    if stage not in ALLOWED:
        return
    for target, _ in _imports(MODULES[module], module_level_only=False):
        other = _stage(target)
        assert other in ALLOWED[stage] | SHARED | {""}, f"{module} ({stage}) imports {target} ({other})"


def test_no_import_cycles_at_module_level() -> None:
    graph = {m: {t for t, _ in _imports(p, module_level_only=True) if t in MODULES and t != m}
             for m, p in MODULES.items()}
    state: dict[str, int] = {}
    stack: list[str] = []

    def walk(node: str) -> None:
        state[node] = 1
        stack.append(node)
        for nxt in sorted(graph[node]):
            if state.get(nxt) == 1:
                cycle = stack[stack.index(nxt):] + [nxt]
                pytest.fail("import cycle: " + " -> ".join(cycle))
            if nxt not in state:
                walk(nxt)
        stack.pop()
        state[node] = 2

    for module in sorted(graph):
        if module not in state:
            walk(module)


def test_every_error_class_lives_in_exceptions() -> None:
    for module, path in MODULES.items():
        if module == "handpin.exceptions":
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ClassDef):
                bases = {ast.unparse(b) for b in node.bases}
                is_error = node.name.endswith("Error") or bases & {"Exception", "ValueError", "RuntimeError"}
                assert not is_error, f"{module} defines the error class {node.name}; it belongs in exceptions.py"
