"""The import direction between gsmpc's parts, read from the source (nothing is imported): the
controllers, the model and the plant stand below the log writers, and the safe-writing module
(gsmpc/files.py) below everything."""

import ast
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parents[2] / "gsmpc"


def imported(path: Path) -> set[str]:
    """The gsmpc modules ``path`` imports, as dotted names (relative imports resolved)."""
    mod = ".".join(path.relative_to(PKG.parent).with_suffix("").parts)
    pkg = mod.rsplit(".", 1)[0]  # the package a relative import starts from (also for __init__)
    out = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                parts = pkg.split(".")
                base = parts[: len(parts) - node.level + 1]
                name = ".".join(base + ([node.module] if node.module else []))
            else:
                name = node.module or ""
            if node.module:
                out.add(name)
            else:
                out.update(f"{name}.{a.name}" for a in node.names)
        elif isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
    return {m for m in out if m == "gsmpc" or m.startswith("gsmpc.")}


def test_imported_resolves_relative_imports():
    got = imported(PKG / "control" / "lqr.py")
    assert "gsmpc.model.fields" in got


#: part -> the parts it must not import
FORBIDDEN = {
    "control": ("gsmpc.logs", "gsmpc.study", "gsmpc.sweep", "gsmpc.cli"),
    "model": ("gsmpc.logs", "gsmpc.control", "gsmpc.plant", "gsmpc.study", "gsmpc.sweep", "gsmpc.cli"),
    "plant": ("gsmpc.logs", "gsmpc.control", "gsmpc.study", "gsmpc.sweep", "gsmpc.cli"),
}


@pytest.mark.parametrize("part", sorted(FORBIDDEN))
def test_part_stays_below(part):
    bad = [(str(f.relative_to(PKG.parent)), m) for f in sorted((PKG / part).rglob("*.py"))
           for m in sorted(imported(f)) if m.startswith(FORBIDDEN[part])]
    assert bad == []


def test_files_module_imports_nothing_of_gsmpc():
    assert imported(PKG / "files.py") == set()


def private_imports(path: Path) -> list[str]:
    """``from gsmpc... import _name`` in ``path``: a private name taken from another module."""
    out = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom) and (node.level or (node.module or "").startswith("gsmpc")):
            out += [a.name for a in node.names if a.name.startswith("_") and not a.name.startswith("__")]
    return out


def test_private_imports_finds_them(tmp_path):
    f = tmp_path / "m.py"
    f.write_text("from .a import b, _c\nfrom gsmpc.x import _d as e\nfrom os import _exit\nfrom . import __version__\n")
    assert private_imports(f) == ["_c", "_d"]


def test_no_module_takes_another_modules_private_names():
    bad = {str(f.relative_to(PKG.parent)): names for f in sorted(PKG.rglob("*.py")) if (names := private_imports(f))}
    assert bad == {}


def module_graph() -> dict[str, set[str]]:
    """gsmpc's modules -> the gsmpc modules each imports (anywhere in it: a lazy import inside a
    function is an arrow too), packages resolved to their __init__."""
    names = {".".join(f.relative_to(PKG.parent).with_suffix("").parts).removesuffix(".__init__"): f
             for f in PKG.rglob("*.py")}

    def resolve(m: str) -> str | None:
        while m and m not in names:  # "from gsmpc.x import name": the module gsmpc.x
            m = m.rpartition(".")[0]
        return m or None

    return {mod: {r for m in imported(f) if (r := resolve(m)) and r != mod} for mod, f in names.items()}


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    index, low, stack, on, out, n = {}, {}, [], set(), [], [0]

    def visit(v):
        index[v] = low[v] = n[0]
        n[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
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
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_cycles_finds_a_loop_and_only_loops():
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert cycles({"a": {"b"}, "b": set()}) == []


def test_no_two_modules_import_each_other_even_lazily():
    graph = module_graph()
    assert "gsmpc.study.scenario_file" in graph["gsmpc.study.scenarios"]
    assert cycles(graph) == []
