"""The preprocessor: macros, conditionals, includes, and where output text comes from."""
from __future__ import annotations

import time
from pathlib import Path

import pytest

from beamsl.base.diagnostics import DiagnosticSink, SourceCache
from beamsl.lang import ast
from beamsl.lang.parse import ERROR_CODES, parse_file, parse_source
from beamsl.lang.preprocess import Preprocessed, preprocess


def pp(text: str, **kw) -> tuple[Preprocessed, DiagnosticSink]:
    sink = DiagnosticSink()
    kw.setdefault("stdlib_dir", Path("/nonexistent-stdlib"))
    return preprocess(text, "main.bsl", sink, **kw), sink


def words(p: Preprocessed) -> list[str]:
    return p.text.split()


def codes(sink: DiagnosticSink) -> list[str]:
    return [d.code for d in sink.items]


# ---------------------------------------------------------------- comments

def test_comments_are_blanked_and_columns_kept():
    p, sink = pp('a /* one */ b // two\n"not // a comment" /* multi\nline */ c\n')
    assert not sink.items
    assert words(p) == ["a", "b", '"not', "//", "a", 'comment"', "c"]
    line3 = p.lines[2]
    assert line3.index("c") == len("line */ ")  # the comment's columns are kept as spaces
    assert p.origin(3, line3.index("c") + 1) == ("main.bsl", 3, 9)


def test_unterminated_comment_is_reported_at_its_start():
    p, sink = pp("x = 1;\n  y /* never\nclosed\n")
    assert codes(sink) == ["E002"]
    d = sink.items[0]
    assert (d.span.line, d.span.col) == (2, 5)
    assert words(p) == ["x", "=", "1;", "y"]


@pytest.mark.parametrize("text, cut", [
    ("x\n/* open\ny\n", True), ("x /* closed */ y\n", False), ("#if 0\nx\n", True),
    ("#if 1\nx\n", False), ("#if 1\n#if 0\nx\n#endif\n", False),
    ("#if 1\n#ifdef NOPE\nx\n", True), ("#if 0\n#else\nx\n", False), ("x\n", False),
])
def test_text_cut_short_by_an_open_comment_or_a_skipped_if(text: str, cut: bool):
    p, sink = pp(text)
    assert p.cut_short is cut
    assert bool(sink.items) is (cut or text.count("#if") > text.count("#endif"))


def test_an_open_comment_in_an_include_does_not_cut_the_main_file(tmp_path: Path):
    (tmp_path / "lib.bsl").write_text("a /* open\n")
    p, sink = pp('#include "lib.bsl"\nb\n', include_dirs=[tmp_path])
    assert codes(sink) == ["E002"] and not p.cut_short and words(p) == ["a", "b"]


# ---------------------------------------------------------------- macros

def test_object_and_function_macros():
    p, sink = pp("#define K 2.5\n#define SQR(x) ((x)*(x))\n#define EMPTY\n"
                 "y = SQR(a + K) EMPTY;\nz = SQR (b);\n")
    assert not sink.items
    assert p.lines == ["y = ((a + 2.5)*(a + 2.5)) ;", "z = ((b)*(b));"]


def test_macros_are_not_expanded_in_strings_or_inside_names():
    p, _ = pp('#define A 1\ns = "A"; AA = A; a.A = 2;\n')
    assert p.lines == ['s = "A"; AA = 1; a.1 = 2;']


def test_self_reference_and_nested_macros_terminate():
    p, sink = pp("#define A A + 1\n#define B(x) C(x) * 2\n#define C(y) (y + A)\nq = B(3);\n")
    assert not sink.items
    assert p.lines == ["q = (3 + A + 1) * 2;"]


def test_zero_argument_macro_and_argument_count_error():
    p, sink = pp("#define F() 7\n#define G(a, b) a - b\nx = F() + G(1, 2) + G(1);\n")
    assert codes(sink) == ["E037"]
    assert "takes 2 arguments, 1 given" in sink.items[0].message
    assert p.lines == ["x = 7 + 1 - 2 + G(1);"]


def test_undef_and_command_line_defines():
    p, sink = pp("#ifdef FAST\nfast\n#endif\nx = LEVEL + TWICE(3);\n#undef LEVEL\ny = LEVEL;\n",
                 defines={"FAST": "", "LEVEL": "4", "TWICE(v)": "(2*v)"})
    assert not sink.items
    assert p.lines == ["fast", "x = 4 + (2*3);", "y = LEVEL;"]


def test_exponential_macro_blowup_stops_with_an_error():
    defs = "#define M0 x\n" + "".join(f"#define M{k} M{k - 1} M{k - 1}\n" for k in range(1, 40))
    t = time.perf_counter()
    p, sink = pp(defs + "y = M39;\n")
    assert time.perf_counter() - t < 10
    assert "E038" in codes(sink)


def test_macro_text_maps_to_the_use_site():
    p, _ = pp("#define SQR(x) ((x)*(x))\n  y = SQR(a) + b;\n")
    line = p.lines[0]
    assert line == "  y = ((a)*(a)) + b;"
    # every column of the expansion maps to the start of "SQR(a)" (column 7)
    for k in range(line.index("(("), line.index(" +")):
        assert p.origin(1, k + 1) == ("main.bsl", 2, 7)
    assert p.origin(1, line.index("b") + 1) == ("main.bsl", 2, 16)
    assert p.origin(1, 3) == ("main.bsl", 2, 3)


# ---------------------------------------------------------------- conditionals

@pytest.mark.parametrize("cond, taken", [
    ("defined(A)", True), ("defined B", False), ("!defined(B) && A == 3", True),
    ("A * 2 + 1 == 7", True), ("(A << 2) > 11 || 0", True), ("A / 2 == 1 && A % 2 == 1", True),
    ("-7 / 2 == -3", True), ("UNDEFINED_NAME", False), ("A ? 0 : 1", False), ("0x10 == 16", True),
])
def test_if_expressions(cond: str, taken: bool):
    p, sink = pp(f"#define A 3\n#if {cond}\nyes\n#else\nno\n#endif\n")
    assert not sink.items
    assert p.lines == (["yes"] if taken else ["no"])


def test_elif_chain_and_nesting():
    src = ("#define V 2\n#if V == 1\none\n#elif V == 2\ntwo\n#ifdef V\n  inner\n#else\n  not\n"
           "#endif\n#elif V == 2\nagain\n#else\nother\n#endif\n#ifndef V\nnever\n#endif\n")
    p, sink = pp(src)
    assert not sink.items
    assert words(p) == ["two", "inner"]


def test_directives_in_skipped_groups_are_ignored():
    p, sink = pp('#if 0\n#include "missing.bsl"\n#error not me\n#bogus\n#if 1\nx\n#endif\n'
                 "#endif\ny\n")
    assert not sink.items
    assert words(p) == ["y"]


@pytest.mark.parametrize("src, code", [
    ("#endif\n", "E039"), ("#else\n", "E039"), ("#if 1\n#else\n#else\n#endif\n", "E039"),
    ("#if 1\n#else\n#elif 1\n#endif\n", "E039"), ("#ifdef X\nx\n", "E040"),
    ("#if 1 +\n#endif\n", "E041"), ("#if 1 / 0\n#endif\n", "E041"), ("#if\n#endif\n", "E041"),
    ("#if " + "(" * 100 + "1" + ")" * 100 + "\n#endif\n", "E041"),
    ("#frobnicate\n", "E035"), ("#define\n", "E036"), ("#define F(a, a) a\n", "E036"),
    ("#define F(1) a\n", "E036"), ("#undef\n", "E036"), ("#include\n", "E033"),
    ("#include missing.bsl\n", "E033"), ("#error stop here\n", "E034"),
])
def test_directive_errors(src: str, code: str):
    _, sink = pp(src)
    assert code in codes(sink)
    assert all(c in ERROR_CODES for c in codes(sink))
    assert all(d.span is not None and d.span.file == "main.bsl" for d in sink.items)


def test_error_directive_message_and_position():
    _, sink = pp("x\n  #error shader needs FOO\n")
    d = sink.items[0]
    assert d.message == "#error shader needs FOO"
    assert (d.span.line, d.span.col) == (2, 3)


def test_unterminated_if_points_at_the_if():
    _, sink = pp("a\n#if 1\nb\n#ifdef Q\nc\n#endif\n")
    assert codes(sink) == ["E040"]
    assert sink.items[0].span.line == 2


# ---------------------------------------------------------------- includes

@pytest.fixture
def tree(tmp_path: Path) -> Path:
    (tmp_path / "proj").mkdir()
    (tmp_path / "inc").mkdir()
    (tmp_path / "std").mkdir()
    return tmp_path


def write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


def test_include_search_order(tree: Path):
    write(tree / "proj" / "a.bsl", "from_proj\n")
    write(tree / "inc" / "a.bsl", "from_inc\n")
    write(tree / "inc" / "b.bsl", "b_from_inc\n")
    write(tree / "std" / "a.bsl", "from_std\n")
    write(tree / "std" / "b.bsl", "b_from_std\n")
    write(tree / "std" / "c.bsl", "c_from_std\n")
    main = str(tree / "proj" / "main.bsl")
    sink = DiagnosticSink()
    p = preprocess('#include "a.bsl"\n#include <a.bsl>\n#include "b.bsl"\n#include "c.bsl"\n',
                   main, sink, include_dirs=[tree / "inc"], stdlib_dir=tree / "std")
    assert not sink.items
    assert words(p) == ["from_proj", "from_inc", "b_from_inc", "c_from_std"]


def test_missing_include_names_the_search_path(tree: Path):
    sink = DiagnosticSink()
    preprocess('x\n  #include "nope.bsl"\n', str(tree / "proj" / "m.bsl"), sink,
               include_dirs=[tree / "inc"], stdlib_dir=tree / "std")
    assert codes(sink) == ["E030"]
    d = sink.items[0]
    assert (d.span.line, d.span.col, d.span.end_col) == (2, 12, 22)  # the quoted name
    assert d.notes[0].message == f"searched: {tree / 'proj'}, {tree / 'inc'}, <stdlib>"


def test_search_path_lists_each_folder_once(tree: Path):
    sink = DiagnosticSink()
    proj = tree / "proj"
    preprocess('#include "nope.bsl"\n#include <nope.bsl>\n', str(proj / "m.bsl"), sink,
               include_dirs=[proj, tree / "inc", proj / ".." / "inc", tree / "std", proj],
               stdlib_dir=tree / "std")
    assert codes(sink) == ["E030", "E030"]
    quoted, angled = (d.notes[0].message for d in sink.items)
    assert quoted == f"searched: {proj}, {tree / 'inc'}, <stdlib>"
    assert angled == f"searched: {proj}, {tree / 'inc'}, <stdlib>"


def test_include_cycle_lists_the_chain(tree: Path):
    write(tree / "proj" / "a.bsl", '#include "b.bsl"\na\n')
    write(tree / "proj" / "b.bsl", 'b\n#include "a.bsl"\n')
    sink = DiagnosticSink()
    t = time.perf_counter()
    p = preprocess('#include "a.bsl"\nmain\n', str(tree / "proj" / "m.bsl"), sink,
                   stdlib_dir=tree / "std")
    assert time.perf_counter() - t < 5
    assert codes(sink) == ["E031"]
    d = sink.items[0]
    assert d.message.endswith("a.bsl -> " + str(tree / "proj" / "b.bsl") + " -> "
                              + str(tree / "proj" / "a.bsl"))
    assert d.span.file == str(tree / "proj" / "b.bsl") and d.span.line == 2
    assert len(d.notes) == 1 and d.notes[0].span.file.endswith("a.bsl")
    assert words(p) == ["b", "a", "main"]


def test_include_explosion_is_bounded(tree: Path):
    for k in range(30):
        write(tree / "proj" / f"f{k}.bsl", f'#include "f{k + 1}.bsl"\n#include "f{k + 1}.bsl"\n')
    write(tree / "proj" / "f30.bsl", "leaf\n")
    sink = DiagnosticSink()
    t = time.perf_counter()
    preprocess('#include "f0.bsl"\n', str(tree / "proj" / "m.bsl"), sink, stdlib_dir=tree / "std")
    assert time.perf_counter() - t < 10
    assert codes(sink) == ["E032"] and "#includes" in sink.items[0].message


def test_pragma_once_and_include_guards(tree: Path):
    write(tree / "proj" / "once.bsl", "#pragma once\nonce\n")
    write(tree / "proj" / "guard.bsl", "#ifndef GUARD_H\n#define GUARD_H\nguarded\n"
                                       '#include "guard.bsl"\n#endif\n')
    sink = DiagnosticSink()
    p = preprocess('#include "once.bsl"\n#include "guard.bsl"\n#include "once.bsl"\n'
                   '#include "guard.bsl"\n', str(tree / "proj" / "m.bsl"), sink,
                   stdlib_dir=tree / "std")
    assert not sink.items
    assert words(p) == ["once", "guarded"]


def test_positions_map_into_the_included_file(tree: Path):
    write(tree / "proj" / "lib.bsl", "// helpers\n\nfloat half(float x) {\n    return x * 0.5;\n}\n"
                                     "float bad(float x) { return x +; }\n")
    main = write(tree / "proj" / "main.bsl",
                 '#include "lib.bsl"\nshader s(float a = 1) {\n    fb = half(a);\n}\n')
    sink = DiagnosticSink()
    sources = SourceCache()
    prog = parse_file(main, sink, stdlib_dir=tree / "std", sources=sources)
    lib = str(tree / "proj" / "lib.bsl")
    assert [d.code for d in sink.items] == ["E010"]
    err = sink.items[0]
    assert (err.span.file, err.span.line, err.span.col) == (lib, 6, 32)
    assert prog is not None
    half = prog.functions[0]
    ret = half.body.body[0]
    assert isinstance(ret, ast.Return) and isinstance(ret.value, ast.Binary)
    assert (ret.span.file, ret.span.line, ret.span.col) == (lib, 4, 5)
    assert (ret.value.span.line, ret.value.span.col, ret.value.span.end_col) == (4, 12, 19)
    assign = prog.shader.body.body[0]
    assert (assign.span.file, assign.span.line, assign.span.col) == (str(main), 3, 5)
    assert prog.files == [str(main), lib]
    assert sources.line(lib, 4) == "    return x * 0.5;"


def test_prelude_comes_first_and_is_listed(tree: Path):
    write(tree / "std" / "phys.bsl", "#define PHYS 1\nfloat physical_ft() { return PHYS; }\n")
    sink = DiagnosticSink()
    prog = parse_source("shader s(float a = PHYS) { }\n", "user.bsl", sink,
                        stdlib_dir=tree / "std", prelude=["phys.bsl"])
    assert not sink.items
    assert prog is not None
    assert [type(i).__name__ for i in prog.items] == ["FunctionDecl", "ShaderDecl"]
    assert prog.files == ["user.bsl", str(tree / "std" / "phys.bsl")]
    assert prog.shader.params[0].default.value == 1
    assert prog.functions[0].span.file == str(tree / "std" / "phys.bsl")


def test_missing_prelude_is_an_error(tree: Path):
    sink = DiagnosticSink()
    parse_source("shader s() { }\n", "user.bsl", sink, stdlib_dir=tree / "std",
                 prelude=["physical.bsl"])
    assert codes(sink) == ["E042"]
    assert str(tree / "std") in sink.items[0].message


def test_non_utf8_include_names_offset_and_line(tree: Path):
    (tree / "proj" / "bin.bsl").write_bytes(b"ok\nab\xffcd\n")
    sink = DiagnosticSink()
    preprocess('#include "bin.bsl"\n', str(tree / "proj" / "m.bsl"), sink, stdlib_dir=tree / "std")
    assert codes(sink) == ["E001"]
    d = sink.items[0]
    assert "0xff" in d.message and "offset 5" in d.message and "line 2" in d.message
    assert (d.span.line, d.span.col) == (2, 3)
    assert d.notes and d.notes[0].span.file == str(tree / "proj" / "m.bsl")
