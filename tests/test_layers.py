"""Imports run one way: no cycle between layers, and the bot never imports the offline products.

Every module's imports are read from its source (``ast``, nothing is
imported), including those inside functions: a lazy import is still a
dependency, only a later one. A *unit* is a subpackage (``processing``,
``sim``, ...) or a top-level module (``engine``, ``config``, ...); an import
inside one unit is its own business, one between two units is an edge of the
layer graph, and that graph must have no cycle.

The QC that runs on the bot (``qc``, beside the pipeline) and the products
made offline from a capture (``products``) are two layers: they once shared
one name, ``science``, which hid a cycle.
"""

from __future__ import annotations

import ast
import functools
from collections.abc import Iterator
from pathlib import Path

import pytest

PACKAGE = "jaiabot_sensors"
SOURCE = Path(__file__).resolve().parent.parent / "src" / PACKAGE

#: Units made and used offline only (export, plots); they need the
#: ``science`` extra and may import anything on the bot.
OFFLINE: frozenset[str] = frozenset({"products"})

#: The shell: the command line hosts the bot's commands and the offline
#: ones alike (``export`` and ``plot`` import the products when run), and the
#: package's face names every layer. Any unit may be imported by them, and
#: none may import them.
SHELL: frozenset[str] = frozenset({"", "__main__", "_entry", "cli", "cli_hub", "cli_science"})


def _module_name(path: Path) -> str:
    parts = path.relative_to(SOURCE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


@functools.cache
def _modules() -> dict[str, Path]:
    return {_module_name(p): p for p in sorted(SOURCE.rglob("*.py")) if "_proto" not in p.parts}


def _imports(name: str, path: Path) -> Iterator[str]:
    """The modules of this package that ``name`` imports, at any depth of its code."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    modules = _modules()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            targets = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.rsplit(".", node.level - 1)[0] if node.level > 1 else package
                base = f"{anchor}.{base}" if base else anchor
            # `from pkg import mod` imports the module pkg.mod when there is one.
            targets = [base]
            targets += [f"{base}.{a.name}" for a in node.names if f"{base}.{a.name}" in modules]
        else:
            continue
        for target in targets:
            if target == PACKAGE or target.startswith(f"{PACKAGE}."):
                yield target


def unit(module: str) -> str:
    """The layer a module belongs to: its subpackage or top-level module ("" the package)."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else ""


@functools.cache  # read only by the tests: the tree does not change during a run
def _graph() -> dict[str, dict[str, set[tuple[str, str]]]]:
    """unit -> unit it imports -> the (module, imported module) pairs that make the edge."""
    graph: dict[str, dict[str, set[tuple[str, str]]]] = {}
    for name, path in _modules().items():
        here = unit(name)
        edges = graph.setdefault(here, {})
        for target in _imports(name, path):
            there = unit(target)
            if there != here and target != PACKAGE:
                edges.setdefault(there, set()).add((name, target))
    return graph


def _cycles(graph: dict[str, dict[str, set[tuple[str, str]]]]) -> list[list[str]]:
    """The strongly connected components of more than one unit (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph.get(v, {}):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def test_science_is_split_into_the_bots_qc_and_the_offline_products() -> None:
    # One name held two layers (the QC that runs on the bot, the products made
    # offline) and hid an import cycle; it must not come back.
    assert not any(name.startswith(f"{PACKAGE}.science.") for name in _modules())
    assert f"{PACKAGE}.qc.qartod" in _modules()
    assert f"{PACKAGE}.products.export" in _modules()


def test_no_import_cycle_between_layers() -> None:
    graph = _graph()
    messages = []
    for cycle in _cycles(graph):
        edges = [
            f"  {a} -> {b}: " + ", ".join(f"{m} imports {t}" for m, t in sorted(graph[a][b]))
            for a in cycle
            for b in cycle
            if b in graph.get(a, {})
        ]
        messages.append(" <-> ".join(cycle) + "\n" + "\n".join(edges))
    assert not messages, "import cycles between layers:\n" + "\n".join(messages)


def test_nothing_imports_the_shell() -> None:
    graph = _graph()
    bad = [
        f"{m} imports {t}"
        for here, edges in graph.items()
        if here not in SHELL
        for there, pairs in edges.items()
        if there in SHELL
        for m, t in sorted(pairs)
    ]
    assert not bad, "the library imports the command line:\n" + "\n".join(bad)


def test_the_bot_never_imports_the_offline_products() -> None:
    graph = _graph()
    bad = [
        f"{m} imports {t}"
        for here, edges in graph.items()
        if here not in OFFLINE | SHELL
        for there, pairs in edges.items()
        if there in OFFLINE
        for m, t in sorted(pairs)
    ]
    assert not bad, "on-bot code imports the offline products:\n" + "\n".join(bad)


@pytest.mark.parametrize(
    ("graph", "expected"),
    [
        ({"a": {"b": set()}, "b": {"c": set()}, "c": {}}, []),
        ({"a": {"b": set()}, "b": {"a": set()}}, [["a", "b"]]),
        (
            {"a": {"b": set()}, "b": {"c": set()}, "c": {"a": set()}, "d": {"a": set()}},
            [["a", "b", "c"]],
        ),
    ],
)
def test_the_cycle_finder_finds_cycles(
    graph: dict[str, dict[str, set[tuple[str, str]]]], expected: list[list[str]]
) -> None:
    assert _cycles(graph) == expected


def test_the_import_reader_sees_lazy_imports() -> None:
    # config imports the processing drivers inside a function: that is an edge too.
    edges = _graph()["config"]
    assert "processing" in edges
    assert unit(f"{PACKAGE}.products.export") == "products"
    assert unit(f"{PACKAGE}.qc.qartod") == "qc"
    assert unit(f"{PACKAGE}.engine") == "engine"
