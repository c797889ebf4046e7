"""The package's layers are one-way: a module imports only from its own layer or the ones below, and
no chain of imports leads back to where it started.

Every ``import`` of every module under ``gazefg/`` counts, at module level or inside a function (a
lazy import is a dependency too). A new module must be placed in :data:`LAYERS`; a new import that
points upward fails here naming the importing module, the line and both layers.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "gazefg"

#: Lowest first. An entry names a module or a subpackage (all its modules); the longest entry that
#: matches a module decides its layer.
LAYERS: list[tuple[str, tuple[str, ...]]] = [
    ("foundation", ("_version", "_fastpath", "errors", "types", "files", "steptable", "registry", "signals",
                    "schema")),
    ("model", ("models", "rig", "scenario", "belief", "world", "sensing")),
    ("reward", ("reward",)),
    ("parts", ("estimators", "policy", "continuous", "planning", "navigation", "perception", "testing")),
    ("worlds and the loop", ("sim", "loop")),
    ("config", ("parts", "config")),
    ("runners", ("study", "cluster", "hw")),
    ("reporting", ("reporting",)),
    ("environments", ("envs",)),
    ("command line", ("commands", "cli", "__main__")),
]


def module_name(path: Path) -> tuple[str, bool]:
    """(dotted name below ``gazefg``, whether it is a package's ``__init__``) of a file in the package."""
    parts = list(path.relative_to(PACKAGE).with_suffix("").parts)
    is_package = parts[-1] == "__init__"
    return ".".join(parts[:-1] if is_package else parts), is_package


MODULES = {module_name(p)[0]: p for p in PACKAGE.rglob("*.py")}


def layer_of(name: str) -> int | None:
    """Index in LAYERS of module ``name`` (dotted, below ``gazefg``); None if no entry matches."""
    best, depth = None, -1
    for i, (_, entries) in enumerate(LAYERS):
        for entry in entries:
            if (name == entry or name.startswith(entry + ".")) and entry.count(".") > depth:
                best, depth = i, entry.count(".")
    return best


def imports(source: str, name: str, is_package: bool) -> list[tuple[int, str]]:
    """(line, dotted module below ``gazefg``; ``""`` for the package root) of every gazefg import in
    ``source``, the text of module ``name``."""
    here = ["gazefg", *name.split(".")] if name else ["gazefg"]
    if not is_package:
        here = here[:-1]
    found = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = here[: len(here) - node.level + 1] if node.level else []
            module = ".".join([*base, *([node.module] if node.module else [])])
            # ``from . import x`` / ``from .pkg import mod`` imports the submodule too
            targets = [module] + [f"{module}.{a.name}" for a in node.names
                                  if f"{module}.{a.name}".removeprefix("gazefg.") in MODULES]
        else:
            continue
        for target in targets:
            if target == "gazefg" or target.startswith("gazefg."):
                found.append((node.lineno, target.removeprefix("gazefg").removeprefix(".")))
    return found


def imports_of(name: str) -> list[tuple[int, str]]:
    path = MODULES[name]
    return imports(path.read_text(), name, path.name == "__init__.py")


def upward(name: str, found: list[tuple[int, str]]) -> list[str]:
    """The imports in ``found`` (of module ``name``) that point above its layer, as messages."""
    own = layer_of(name)
    problems = []
    for line, target in found:
        if target == "":
            problems.append(f"line {line}: the package root gazefg (a facade): import the module itself")
            continue
        theirs = layer_of(target)
        if theirs is not None and theirs > own:
            problems.append(f"line {line}: gazefg.{target} ({LAYERS[theirs][0]})")
    return problems


def test_every_module_has_a_layer():
    unplaced = sorted(n for n in MODULES if n and layer_of(n) is None)
    assert not unplaced, f"place these modules in a layer of tests/test_layers.py LAYERS: {unplaced}"


@pytest.mark.parametrize("name", sorted(n for n in MODULES if n))
def test_no_module_imports_a_layer_above_its_own(name):
    problems = upward(name, imports_of(name))
    assert not problems, f"gazefg.{name} ({LAYERS[layer_of(name)][0]}) imports upward: " + "; ".join(problems)


def test_no_import_cycles():
    graph = {n: {t for _, t in imports_of(n) if t in MODULES and t != n} for n in MODULES if n}
    state: dict[str, int] = {}  # 1: on the current path, 2: done

    def visit(node: str, path: list[str]) -> list[str] | None:
        state[node] = 1
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 1:
                return [*path[path.index(nxt):], nxt]
            if nxt not in state:
                cycle = visit(nxt, [*path, nxt])
                if cycle:
                    return cycle
        state[node] = 2
        return None

    for start in sorted(graph):
        if start not in state:
            cycle = visit(start, [start])
            assert cycle is None, "import cycle: " + " → ".join(f"gazefg.{m}" for m in cycle)


def test_the_check_catches_a_lazy_upward_import():
    """The checks above can fail: a world that imports the reporting layer inside a function, and
    a module that imports the package root, are both reported with their lines."""
    source = "from ..models import wrap\n\ndef f():\n    from ..reporting import figures\n    import gazefg\n"
    found = imports(source, "sim.kinematic", is_package=False)
    assert (1, "models") in found and (4, "reporting") in found and (4, "reporting.figures") in found
    assert upward("sim.kinematic", found) == [
        "line 4: gazefg.reporting (reporting)", "line 4: gazefg.reporting.figures (reporting)",
        "line 5: the package root gazefg (a facade): import the module itself"]
    assert upward("reporting.figures", imports("from ..sim.bullet import BulletFrame\n", "reporting.figures",
                                               False)) == []
