"""The import graph of beamsl, read from the source of every module (function-level imports
included): it has no cycle, and it runs in layers, base -> lang (front end) -> compile ->
render -> io/cli, with no module importing from a layer above its own.  LAYER_OF places
every module; a module missing from it (a new one) fails until it is placed there."""
from __future__ import annotations

import ast
from pathlib import Path


PACKAGE = Path(__file__).resolve().parent.parent / "beamsl"

LAYERS = ("base", "lang", "compile", "render", "io")  # bottom to top

# Module -> layer.  Keys are paths under beamsl/ without ".py", dotted: when modules move
# into subpackages, "check" becomes "lang.check" and a package's own file "lang.__init__".
LAYER_OF = {
    # base: messages, reading user files, paths, atomic writes, image files (textures read
    # images, so image files sit below the renderer)
    "diagnostics": "base", "inputs": "base", "paths": "base", "atomic": "base",
    "image_io": "base",
    # lang: preprocess, lex, parse, the typed AST, checker, shader kinds, builtin and op
    # tables, op semantics, folding, the reference interpreter and what it calls
    "preprocess": "lang", "lex": "lang", "grammar": "lang", "parse": "lang",
    "nesting_limit": "lang", "ast": "lang", "types": "lang", "printer": "lang",
    "check": "lang", "shader_kinds": "lang", "builtins": "lang", "ops": "lang",
    "semantics": "lang", "fold": "lang", "interp": "lang", "noise": "lang", "spline": "lang",
    # compile: analyses, optimiser, OpenCL code generation and kernel template, the
    # compile pipeline (beamsl.compile, Shader)
    "analysis": "compile", "optimise": "compile", "codegen_cl": "compile",
    "kernel": "compile", "c_text": "compile", "compiler": "compile",
    # render: scene data, beam generation, binning and culling, binding a shader to a
    # scene, the two backends, render(), NaN diagnosis
    "beams": "render", "camera": "render", "medium": "render", "texture": "render",
    "budget": "render", "generate": "render", "geometry": "render", "binning": "render",
    "culling": "render", "pocl_cache": "render", "bind": "render", "progress": "render",
    "render_cl": "render", "render_interp": "render", "render": "render",
    "debugnan": "render",
    # io/cli: scene files, the CLI, the public package
    "scene_schema": "io", "scene": "io", "cli": "io", "__init__": "io",
}

# Imports that break the rules today, each with what removes it; the tests fail once one
# is gone, so that it is taken off this list.


def module_key(path: Path, package: Path) -> str:
    return ".".join(path.relative_to(package).with_suffix("").parts)


def _resolve(parts: list[str], modules: set[str]) -> str | None:
    """The module a dotted path inside the package names (a package: its __init__)."""
    for key in (".".join(parts), ".".join([*parts, "__init__"])):
        if key in modules:
            return key
    return None


def import_graph(package: Path) -> dict[str, set[str]]:
    """Module -> the package's modules it imports, anywhere in its source."""
    files = {module_key(p, package): p for p in sorted(package.rglob("*.py"))}
    modules = set(files)
    graph: dict[str, set[str]] = {}
    for key, path in files.items():
        here = key.split(".")[:-1]  # the package holding this file
        deps: set[str] = set()
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), str(path))):
            targets: list[list[str]] = []
            if isinstance(node, ast.Import):
                targets = [a.name.split(".")[1:] for a in node.names
                           if a.name.split(".")[0] == package.name]
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    base = here[:len(here) - (node.level - 1)] if node.level > 1 else here
                elif (node.module or "").split(".")[0] == package.name:
                    base = []
                else:
                    continue
                base = base + (node.module or "").split(".")[0 if node.level else 1:]
                base = [p for p in base if p]
                targets = [[*base, a.name] if _resolve([*base, a.name], modules) else base
                           for a in node.names]
            for parts in targets:
                dep = _resolve(parts, modules)
                if dep is not None and dep != key:
                    deps.add(dep)
        graph[key] = deps
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def reaches(graph: dict[str, set[str]], start: str, goal: str) -> bool:
    seen, todo = {start}, [start]
    while todo:
        for w in graph.get(todo.pop(), ()):
            if w == goal:
                return True
            if w not in seen:
                seen.add(w)
                todo.append(w)
    return False


GRAPH = import_graph(PACKAGE)


def test_every_module_has_a_layer() -> None:
    unplaced = sorted(set(GRAPH) - set(LAYER_OF))
    assert not unplaced, f"place these modules in LAYER_OF (tests/test_layers.py): {unplaced}"
    gone = sorted(set(LAYER_OF) - set(GRAPH))
    assert not gone, f"LAYER_OF names modules that no longer exist: {gone}"
    assert set(LAYER_OF.values()) <= set(LAYERS)


def test_no_module_imports_from_a_layer_above_its_own() -> None:
    rank = {layer: i for i, layer in enumerate(LAYERS)}
    up = sorted(f"{a} ({LAYER_OF[a]}) imports {b} ({LAYER_OF[b]})"
                for a, deps in GRAPH.items() for b in deps
                if a in LAYER_OF and b in LAYER_OF and rank[LAYER_OF[b]] > rank[LAYER_OF[a]])
    assert not up, "\n".join(up)


def test_the_import_graph_has_no_cycle() -> None:
    assert cycles(GRAPH) == []


def test_the_backends_never_import_each_other() -> None:
    assert not reaches(GRAPH, "render_cl", "render_interp")
    assert not reaches(GRAPH, "render_interp", "render_cl")
    # both sit on the binding stage; the compile pipeline knows neither
    assert "bind" in GRAPH["render_cl"] and "bind" in GRAPH["render_interp"]
    assert not reaches(GRAPH, "compiler", "bind")


def test_the_graph_sees_every_form_of_import(tmp_path: Path) -> None:
    pkg = tmp_path / "beamsl"
    (pkg / "lang").mkdir(parents=True)
    files = {
        "__init__.py": "from .lang import check\nfrom . import top\n",
        "top.py": "import os\ndef late():\n    from .lang.check import run\n",
        "lang/__init__.py": "",
        "lang/check.py": "import beamsl.top\nfrom ..other import x\nfrom beamsl import top\n",
        "other.py": "def f():\n    import beamsl.lang\n",
    }
    for name, text in files.items():
        (pkg / name).write_text(text)
    graph = import_graph(pkg)
    assert graph == {"__init__": {"lang.check", "top"}, "top": {"lang.check"},
                     "lang.__init__": set(), "lang.check": {"top", "other"},
                     "other": {"lang.__init__"}}
    assert cycles(graph) == [["lang.check", "top"]]
    assert cycles({"a": {"b"}, "b": set()}) == []

