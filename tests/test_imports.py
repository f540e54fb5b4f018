"""The house's import rules (docs/architecture.md "Which way imports go"), read from the source:
no import circle between modules or between selfplay's subpackages, and no package importing one
above it."""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("engine", "games", "networks", "selfplay")
# What each package may import of the others: games and engine import none (the engine knows
# games through protocols), networks fills engine's protocols and never reaches into selfplay.
ALLOWED = {"games": set(), "engine": set(), "networks": {"engine"},
           "selfplay": {"engine", "games", "networks"}}


def _modules() -> dict[str, Path]:
    found = {}
    for package in PACKAGES:
        for path in (ROOT / package).rglob("*.py"):
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            found[".".join(parts)] = path
    return found


MODULES = _modules()


def _imports(module: str) -> set[str]:
    """The project modules ``module`` imports, at top level or inside functions (not those
    under ``if TYPE_CHECKING:``)."""
    path = MODULES[module]
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    tree = ast.parse(path.read_text())
    # Imports for type checking only never run, so they make no circle.
    typing_only = {id(inner) for node in ast.walk(tree) if isinstance(node, ast.If)
                   and ast.unparse(node.test).endswith("TYPE_CHECKING") for inner in node.body}
    names = set()
    for node in ast.walk(tree):
        if id(node) in typing_only:
            continue
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(anchor + ([base] if base else []))
            names.update(f"{base}.{alias.name}" for alias in node.names)
    found = set()
    for name in names:
        while name and name not in MODULES:  # a name inside a module, or outside the project
            name = name.rpartition(".")[0]
        if name and name != module:
            found.add(name)
    return found


GRAPH = {module: _imports(module) for module in MODULES}


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one node (Tarjan)."""
    index, low, stack, on_stack, components = {}, {}, [], set(), []

    def visit(node):
        index[node] = low[node] = len(index)
        stack.append(node)
        on_stack.add(node)
        for other in graph[node]:
            if other not in index:
                visit(other)
                low[node] = min(low[node], low[other])
            elif other in on_stack:
                low[node] = min(low[node], index[other])
        if low[node] == index[node]:
            component = []
            while not component or component[-1] != node:
                component.append(stack.pop())
                on_stack.discard(component[-1])
            if len(component) > 1:
                components.append(sorted(component))

    for node in sorted(graph):
        if node not in index:
            visit(node)
    return components


def test_the_checker_finds_a_circle():
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert _cycles({"a": {"b"}, "b": set()}) == []


def test_no_import_circle_between_modules():
    assert _cycles(GRAPH) == []


def _group(module: str) -> str:
    """selfplay's subpackage (selfplay.training, selfplay.replay, ...) or the top package."""
    parts = module.split(".")
    if parts[0] == "selfplay" and len(parts) > 2:
        return ".".join(parts[:2])
    return parts[0] if parts[0] != "selfplay" else module


def test_no_import_circle_between_selfplays_subpackages():
    groups: dict[str, set[str]] = {}
    for module, imported in GRAPH.items():
        if module.startswith("selfplay"):
            groups.setdefault(_group(module), set()).update(
                _group(other) for other in imported if other.startswith("selfplay"))
    for group, imported in groups.items():
        imported.discard(group)
    assert _cycles(groups) == []


@pytest.mark.parametrize("package", PACKAGES)
def test_a_package_imports_only_those_below_it(package):
    wrong = sorted(f"{module} -> {other}" for module, imported in GRAPH.items()
                   if module.split(".")[0] == package for other in imported
                   if other.split(".")[0] not in ALLOWED[package] | {package})
    assert wrong == []
