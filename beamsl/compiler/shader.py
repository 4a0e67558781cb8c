"""The compile pipeline as one object: source -> checked program -> (per scene)
optimised body -> OpenCL C.  ``beamsl.compile`` returns a ``Shader``."""
from __future__ import annotations

import functools
import hashlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from ..base.diagnostics import BeamslError, CompileError, Diagnostic, DiagnosticSink, SourceCache
from ..base.inputs import MAX_SOURCE_BYTES, OUTSIDE, UNCONFINED, FileAccess, read_limited
from ..base.paths import STDLIB_DIR
from ..lang import ast as A
from ..lang.builtins import Overload
from ..lang.check import CheckResult, check
from ..lang.fold import FoldError, fold, python_value
from ..lang.shader_kinds import SHADER_KINDS, ShaderKind
from ..lang.types import Type
from .generator_kernel import GeneratorSource, generator_source
from .opencl_kernel import KernelSource, kernel_source
from .optimise import PASSES, Specialisation, optimise


@dataclass
class ParamInfo:
    """A shader parameter as a host application sees it."""

    name: str
    type: str
    default: Any
    metadata: dict[str, Any]
    attribute: bool
    interactive: bool
    line: int

    def to_dict(self) -> dict[str, Any]:
        return dict(vars(self))


@dataclass
class Shader:
    """A checked shader, ready to be specialised and compiled for a scene."""

    program: A.Program
    result: CheckResult
    sources: SourceCache
    diagnostics: list[Diagnostic]
    source_hash: str
    _kernels: dict[str, KernelSource] = field(default_factory=dict, repr=False)
    _generators: dict[str, GeneratorSource] = field(default_factory=dict, repr=False)

    @property
    def name(self) -> str:
        return self.program.shader.name  # type: ignore[union-attr]

    @property
    def decl(self) -> A.ShaderDecl:
        sh = self.program.shader
        assert sh is not None
        return sh

    @property
    def params(self) -> list[ParamInfo]:
        out = []
        for p in self.decl.params:
            try:
                default = python_value(fold(p.default))
            except FoldError:
                default = None
            meta = {m.name: m.value for m in p.metadata}
            out.append(ParamInfo(p.name, p.type_name, default, meta, p.is_attribute,
                                 p.interactive, p.span.line))
        return out

    @property
    def texture_params(self) -> list[str]:
        """The string parameters whose values name textures (``tex(ramp, s)``)."""
        return list(self._texture_params)

    @functools.cached_property
    def _texture_params(self) -> tuple[str, ...]:
        # a checked program is not changed after, and every render asks
        strings = {p.name for p in self.decl.params if p.type_name == "string"}
        return tuple(dict.fromkeys(
            n.args[0].id for n in A.walk(self.program)
            if isinstance(n, A.Call) and isinstance(n.ref, Overload)
            and n.ref.resource == "texture" and n.args
            and isinstance(n.args[0], A.Name) and n.args[0].id in strings))

    def param(self, name: str) -> A.ShaderParam | None:
        for p in self.decl.params:
            if p.name == name:
                return p
        return None

    @property
    def warnings(self) -> list[Diagnostic]:
        return [d for d in self.diagnostics if d.severity == "warning"]

    def info(self) -> dict[str, Any]:
        """What ``beamslc info`` prints: parameters, attributes, textures, builtins."""
        r = self.result
        written = self.decl.outputs_written
        kind = r.kind
        return {
            "name": self.name,
            "kind": self.decl.kind,
            "file": self.program.main_file,
            "parameters": [p.to_dict() for p in self.params if not p.attribute],
            "attributes": [p.to_dict() for p in self.params if p.attribute],
            "outputs_defined": sorted(written),
            # the result's outputs that keep their physically-based default (a generator's:
            # every output that keeps its default)
            **({"outputs_physical": sorted(
                o.name for o in kind.outputs if o.default_fn is not None
                and o.name in kind.result_outputs(written) and o.name not in written)}
               if kind.runner == "render" else {"outputs_default": sorted(
                   o.name for o in kind.outputs if o.default_fn is not None
                   and o.name not in written)}),
            **({f"writes_{kind.override}": r.writes_override} if kind.override else {}),
            "textures": list(r.textures),
            "texture_params": self.texture_params,
            "builtins": list(r.builtins_used),
            "functions": list(r.functions_used),
            "globals": list(r.globals_used),
            "files": list(self.program.files),
        }

    def optimised_body(self, spec: Specialisation | None,
                       passes: tuple[str, ...] = PASSES) -> A.Block:
        """The shader body after ``passes`` (see beamsl.compiler.optimise) under ``spec``."""
        return optimise(self.program, spec, passes, self.result.kind)

    def kernel(self, spec: Specialisation | None, *, lanes: int = 16, tile: int = 32,
               passes: tuple[str, ...] = PASSES, all_pairs: bool = False,
               debug_nan: bool = False, kernel_model: int = 1,
               layout: str = "blocks") -> KernelSource:
        """Generated OpenCL for this shader under ``spec``; cached by content."""
        key = hashlib.sha256(repr((self.source_hash, _spec_key(spec), lanes, tile, passes,
                                   all_pairs, debug_nan, kernel_model, layout)
                                  ).encode()).hexdigest()
        ks = self._kernels.get(key)
        if ks is None:
            body = self.optimised_body(spec, passes + (() if "inline" in passes else
                                                       ("inline",)))
            ks = kernel_source(body, self.decl, self.result.kind, lanes=lanes, tile=tile,
                               all_pairs=all_pairs, debug_nan=debug_nan,
                               kernel_model=kernel_model, hoist="hoist" in passes,
                               layout=layout)
            self._kernels[key] = ks
        return ks


    def generator_kernel(self, spec: Specialisation | None,
                         passes: tuple[str, ...] = PASSES) -> GeneratorSource:
        """Generated OpenCL for this generator shader under ``spec``; cached by content."""
        key = hashlib.sha256(repr(("generate", self.source_hash, _spec_key(spec), passes)
                                  ).encode()).hexdigest()
        gs = self._generators.get(key)
        if gs is None:
            body = self.optimised_body(spec, passes + (() if "inline" in passes else
                                                       ("inline",)))
            gs = generator_source(body, self.decl, self.result.kind)
            self._generators[key] = gs
        return gs


def _spec_key(spec: Specialisation | None) -> Any:
    if spec is None:
        return None
    def norm(d: Mapping[str, Any]) -> tuple:
        return tuple(sorted((k, repr(np.asarray(v).tolist() if not isinstance(v, str) else v))
                            for k, v in d.items()))
    return (norm(spec.params), norm(spec.scene), tuple(sorted(spec.interactive)))


def compile(source: str | Path, *, filename: str | None = None,
            defines: Mapping[str, str] | None = None,
            include: Sequence[str | Path] = (), disabled_warnings: Sequence[str] = (),
            werror: bool = False, access: FileAccess = UNCONFINED) -> Shader:
    """Parse and check a shader given as source text or as a path to a ``.bsl`` file.

    ``access`` (beamsl.base.inputs) says which files may be read: in confined mode the shader
    file, the ``include`` folders and every ``#include`` must lie under its folders.
    Raises ``CompileError`` (with structured ``.diagnostics``) when it has errors.
    """
    from ..lang.parse import parse_source
    from ..base.diagnostics import show
    from ..lang.preprocess import decode_source

    sink = DiagnosticSink(disabled_warnings, werror)
    sources = SourceCache()
    for d in include:
        if access.allowed(d) is None:
            raise CompileError([Diagnostic(
                "error", "E044", f"include folder {show(str(d), 160)}: {OUTSIDE}",
                _file_span(str(d)))])
    if isinstance(source, Path) or (isinstance(source, str) and "\n" not in source
                                    and source.endswith(".bsl")):
        path = Path(source)
        try:
            data = read_limited(access.check(path, "shader"), MAX_SOURCE_BYTES, "shader")
        except BeamslError as exc:
            raise CompileError([Diagnostic("error", "E043" if access.allowed(path) else "E044",
                                           exc.message, _file_span(str(path)))]) from None
        decoded = decode_source(data, filename or str(path), sink)
        if decoded is None:
            raise CompileError(sink.sorted(), sources)
        text = decoded
        name = filename or str(path)
        include = [path.parent, *include]
    else:
        text = str(source)
        name = filename or "<string>"
    def parse(kind: ShaderKind) -> A.Program | None:
        return parse_source(text, name, sink, include_dirs=[Path(p) for p in include],
                            defines=defines, stdlib_dir=STDLIB_DIR, sources=sources,
                            prelude=kind.prelude, access=access)

    # a kind's prelude comes first, but the kind is known only once the file is parsed:
    # assume the table's first kind, and parse again under the kind declared if it differs
    first = next(iter(SHADER_KINDS.values()))
    before = len(sink.items)
    program = parse(first)
    declared = (SHADER_KINDS.get(program.shader.kind)
                if program is not None and program.shader is not None else None)
    if declared is not None and declared.prelude != first.prelude:
        del sink.items[before:]
        program = parse(declared)
    result = None
    if program is not None and not sink.has_errors:
        result = check(program, sink)
    if sink.has_errors or result is None or program is None:
        if not sink.has_errors:
            sink.error("E118", "no shader found", _file_span(name))
        raise CompileError(sink.sorted(), sources)
    digest = hashlib.sha256(text.encode() + repr(sorted((defines or {}).items()))
                            .encode("utf-8", "backslashreplace"))
    for f in program.files:
        try:
            digest.update(read_limited(f, MAX_SOURCE_BYTES, "source"))
        except BeamslError:
            pass
    return Shader(program, result, sources, sink.sorted(), digest.hexdigest())


def _file_span(name: str):
    from ..base.diagnostics import Span
    return Span(name, 0, 0, 0, 0)


__all__ = ["compile", "Shader", "ParamInfo", "CompileError", "Type"]
