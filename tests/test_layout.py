"""The rules of docs/architecture.md, checked on the source.

The layers are read from the ``layers`` block of docs/architecture.md: a unit
(a sub-package or a top-level module of ``handpin``) imports only units on
lower lines, counting lazy imports inside functions and type-only imports; no
two modules import each other, however indirectly; no module uses a private
name of another package; every error class lives in ``exceptions.py``.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGE = ROOT / "handpin"
ARCHITECTURE = ROOT / "docs" / "architecture.md"


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _imports(path: Path) -> list[tuple[str, list[str]]]:
    """(imported module, imported names) of every absolute handpin import in a file: lazy and type-only ones too.

    ``from handpin.x import y`` where ``y`` is a module counts as an import of ``handpin.x.y``.
    """
    found: list[tuple[str, list[str]]] = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found.extend((alias.name, []) for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [alias.name for alias in node.names]
            found.append((node.module, names))
            found.extend((f"{node.module}.{n}", []) for n in names if f"{node.module}.{n}" in MODULES)
    return [(name, names) for name, names in found if name == "handpin" or name.startswith("handpin.")]


MODULES = {_module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}
FACE = "handpin"  # the package's own __init__.py: lazy re-exports of the public names, not an edge


def _unit(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else ""


def _layers() -> dict[str, int]:
    """unit -> its line in the ``layers`` block of docs/architecture.md, counted from the bottom (0)."""
    match = re.search(r"```layers\n(.*?)```", ARCHITECTURE.read_text(), re.S)
    assert match, "docs/architecture.md has no ```layers block"
    lines = [line.split("#")[0].split() for line in match.group(1).strip().splitlines()]
    return {unit: height for height, units in enumerate(reversed(lines)) for unit in units}


LAYERS = _layers()


def test_every_unit_has_a_layer() -> None:
    units = {_unit(m) for m in MODULES if m != FACE}
    assert units - set(LAYERS) == set(), "units missing from the layers block of docs/architecture.md"
    assert set(LAYERS) - units == set(), "the layers block names units that do not exist"


@pytest.mark.parametrize("module", sorted(set(MODULES) - {FACE}))
def test_imports_go_down_the_layers(module: str) -> None:
    unit = _unit(module)
    for target, _ in _imports(MODULES[module]):
        assert target != FACE, f"{module} imports the package's face {FACE}: import from the defining module"
        other = _unit(target)
        if other == unit:
            continue
        assert unit in LAYERS and other in LAYERS and LAYERS[other] < LAYERS[unit], (
            f"{module} ({unit}, layer {LAYERS.get(unit)}) imports {target} ({other}, layer {LAYERS.get(other)}): "
            "imports go down the layers of docs/architecture.md"
        )


@pytest.mark.parametrize("module", sorted(MODULES))
def test_no_private_names_across_packages(module: str) -> None:
    package = module.rsplit(".", 1)[0] if not MODULES[module].name == "__init__.py" else module
    for target, names in _imports(MODULES[module]):
        target_package = target.rsplit(".", 1)[0]
        if target.rsplit(".", 1)[-1].startswith("_") and target_package != package:
            if target == "handpin._version":  # the version's leaf module: the face and the poses header read it
                continue
            pytest.fail(f"{module} imports the private module {target}")
        if target_package != package and target != package:
            private = [n for n in names if n.startswith("_") and n != "__version__"]
            assert not private, f"{module} imports private names {private} from {target}"


def test_no_import_cycles_counting_lazy_and_type_only_imports() -> None:
    graph = {m: {t for t, _ in _imports(p) if t in MODULES and t != m} for m, p in MODULES.items() if m != FACE}
    graph = {m: targets - {FACE} for m, targets in graph.items()}
    state: dict[str, int] = {}
    stack: list[str] = []

    def walk(node: str) -> None:
        state[node] = 1
        stack.append(node)
        for nxt in sorted(graph[node]):
            if state.get(nxt) == 1:
                cycle = stack[stack.index(nxt) :] + [nxt]
                pytest.fail("import cycle: " + " -> ".join(cycle))
            if nxt not in state:
                walk(nxt)
        stack.pop()
        state[node] = 2

    for module in sorted(graph):
        if module not in state:
            walk(module)


def test_the_benchmarks_use_only_public_names() -> None:
    for path in sorted((ROOT / "benchmarks").glob("*.py")):
        for target, names in _imports(path):
            assert not any(part.startswith("_") for part in target.split(".")), f"{path.name} imports {target}"
            private = [n for n in names if n.startswith("_")]
            assert not private, f"{path.name} imports private names {private} from {target}"


def test_every_error_class_lives_in_exceptions() -> None:
    for module, path in MODULES.items():
        if module == "handpin.exceptions":
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ClassDef):
                bases = {ast.unparse(b) for b in node.bases}
                is_error = node.name.endswith("Error") or bases & {"Exception", "ValueError", "RuntimeError"}
                assert not is_error, f"{module} defines the error class {node.name}; it belongs in exceptions.py"
