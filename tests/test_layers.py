"""The import graph of beamsl, read from the source of every module (function-level imports
included): it has no cycle, and it runs in layers, base -> lang (front end) -> compile ->
render -> io/cli, with no module importing from a layer above its own.  A module's layer is
its subpackage's (LAYER_OF_PACKAGE); only the CLI and the public package sit at the top
level, so a module put anywhere else fails until it is placed."""
from __future__ import annotations

import ast
from pathlib import Path


PACKAGE = Path(__file__).resolve().parent.parent / "beamsl"

LAYERS = ("base", "lang", "compile", "render", "io")  # bottom to top

LAYER_OF_PACKAGE = {
    # messages, reading user files, paths, atomic writes, image files (textures read
    # images, so image files sit below the renderer)
    "base": "base",
    # preprocess, lex, parse, the typed AST, checker, shader kinds, builtin and op tables,
    # op semantics, folding, the reference interpreter and what it calls
    "lang": "lang",
    # analyses, optimiser, OpenCL code generation and the kernel's source, beamsl.compile
    "compiler": "compile",
    # scene data, binning and culling, binding a shader to a scene, the two backends,
    # render(), NaN diagnosis; making beams
    "renderer": "render", "generation": "render",
    # surfaces lit by the lights (they read the lights and occluders of generation)
    "shading": "render",
    # scene files
    "io": "io",
}
TOP_LEVEL = {"cli", "__init__"}  # the CLI and the public package: layer io


def layer_of(module: str) -> str | None:
    """The layer of a module key ("lang.check"), or None where it has none."""
    package, _, rest = module.partition(".")
    if not rest:
        return "io" if module in TOP_LEVEL else None
    return LAYER_OF_PACKAGE.get(package)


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
    unplaced = sorted(m for m in GRAPH if layer_of(m) is None)
    assert not unplaced, (f"put these modules in a subpackage of LAYER_OF_PACKAGE "
                          f"(tests/test_layers.py): {unplaced}")
    packages = {m.split(".")[0] for m in GRAPH if "." in m}
    assert packages == set(LAYER_OF_PACKAGE), "a subpackage without modules, or one unplaced"
    assert set(LAYER_OF_PACKAGE.values()) <= set(LAYERS)


def test_no_module_imports_from_a_layer_above_its_own() -> None:
    rank = {layer: i for i, layer in enumerate(LAYERS)}
    layer = {m: layer_of(m) for m in GRAPH}
    up = sorted(f"{a} ({layer[a]}) imports {b} ({layer[b]})"
                for a, deps in GRAPH.items() for b in deps
                if layer[a] and layer[b] and rank[layer[b]] > rank[layer[a]])
    assert not up, "\n".join(up)


def test_the_import_graph_has_no_cycle() -> None:
    assert cycles(GRAPH) == []


def test_the_backends_never_import_each_other() -> None:
    cl, interp = "renderer.opencl", "renderer.interpreted"
    assert not reaches(GRAPH, cl, interp) and not reaches(GRAPH, interp, cl)
    # both sit on the binding stage; the compile pipeline knows neither
    assert "renderer.bind" in GRAPH[cl] and "renderer.bind" in GRAPH[interp]
    assert not any(reaches(GRAPH, m, "renderer.bind") for m in GRAPH if m.startswith("compiler."))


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

