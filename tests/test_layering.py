"""The direction of imports (DESIGN.md), checked on the source: every import statement of every
module of the package, module level or inside a function, except those under
``if TYPE_CHECKING:`` (never executed).

- the estimators import nothing from sim, telemetry, viz or the replay layer;
- sim imports nothing from the estimators (the on-board loop goes through toolkit.flight);
- viz imports nothing from telemetry or the estimators;
- telemetry imports nothing from the estimators or analysis;
- there are no import cycles.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parent.parent / "toolkit"
#: the layer above everything: modules that compose the others
REPLAY_LAYER = ("toolkit.replay", "toolkit.views", "toolkit.demo", "toolkit.flight", "toolkit.cli")


def module_name(p: Path) -> str:
    rel = p.relative_to(PKG.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _type_checking(node: ast.If) -> bool:
    t = node.test
    return (isinstance(t, ast.Name) and t.id == "TYPE_CHECKING") or (
        isinstance(t, ast.Attribute) and t.attr == "TYPE_CHECKING"
    )


def imports_of(p: Path) -> set[str]:
    """Every toolkit module ``p`` imports (``from toolkit.a import b`` counts toolkit.a.b when
    that is a module, else toolkit.a)."""
    tree = ast.parse(p.read_text(), filename=str(p))
    me = module_name(p)
    pkg = me if p.name == "__init__.py" else me.rpartition(".")[0]
    out: set[str] = set()

    def visit(node: ast.AST) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.If) and _type_checking(child):
                for sub in child.orelse:
                    visit(sub)
                continue
            if isinstance(child, ast.Import):
                out.update(a.name for a in child.names if a.name.startswith("toolkit"))
            elif isinstance(child, ast.ImportFrom):
                if child.level:
                    base = pkg.rsplit(".", child.level - 1)[0] if child.level > 1 else pkg
                    mod = f"{base}.{child.module}" if child.module else base
                else:
                    mod = child.module or ""
                if mod.startswith("toolkit"):
                    for a in child.names:
                        sub = f"{mod}.{a.name}"
                        out.add(sub if sub in MODULES else mod)
            visit(child)

    visit(tree)
    out.discard(me)
    return out


MODULES = {module_name(p) for p in PKG.rglob("*.py")}
GRAPH = {module_name(p): imports_of(p) for p in PKG.rglob("*.py")}


def _in(mod: str, pkg: str) -> bool:
    return mod == pkg or mod.startswith(pkg + ".")


def violations(src_pkg: str, forbidden: tuple[str, ...]) -> list[str]:
    return sorted(
        f"{m} imports {t}"
        for m, targets in GRAPH.items()
        if _in(m, src_pkg)
        for t in targets
        if any(_in(t, f) for f in forbidden)
    )


def test_the_graph_was_read() -> None:
    # a parser that saw nothing would pass every rule below
    assert len(GRAPH) > 40
    assert "toolkit.estimators.engine" in GRAPH["toolkit.estimators.sskf"]
    assert "toolkit.telemetry.reader" in GRAPH["toolkit.replay"]


@pytest.mark.parametrize(
    ("src", "forbidden"),
    [
        ("toolkit.estimators", ("toolkit.sim", "toolkit.telemetry", "toolkit.viz", *REPLAY_LAYER)),
        ("toolkit.sim", ("toolkit.estimators",)),
        ("toolkit.viz", ("toolkit.telemetry", "toolkit.estimators")),
        ("toolkit.telemetry", ("toolkit.estimators", "toolkit.analysis")),
    ],
)
def test_layer_imports_nothing_from_the_forbidden_layers(src: str, forbidden: tuple) -> None:
    assert violations(src, forbidden) == []


def test_no_import_cycles() -> None:
    """Tarjan's strongly connected components of the module graph: every one a single module."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    cycles: list[list[str]] = []
    counter = [0]

    def strong(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in GRAPH.get(v, ()):
            if w not in GRAPH:
                continue
            if w not in index:
                strong(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                cycles.append(sorted(comp))

    import sys

    sys.setrecursionlimit(10_000)
    for v in GRAPH:
        if v not in index:
            strong(v)
    # a package's __init__ importing its own submodules is not a cycle between concepts
    cycles = [c for c in cycles if not all(_in(m, c[0]) for m in c)]
    assert cycles == []


def test_every_module_imports() -> None:
    """A broken project module fails the suite (it never shows as a skip)."""
    import importlib

    for m in sorted(MODULES):
        if m.endswith("__main__"):
            continue
        importlib.import_module(m)
