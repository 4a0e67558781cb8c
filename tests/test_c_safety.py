"""No outside text can change the tokens of the generated OpenCL C.

File names, folder names, string parameters and metadata reach the kernel source only
inside comments, through ``c_text.c_comment_text``; these tests attack that function and
then compile (and render) one shader from hostile paths, comparing the C tokens with the
same shader compiled from a benign path.
"""
from __future__ import annotations

import re
from pathlib import Path
from urllib.parse import unquote

import numpy as np
import pyopencl as cl
import pytest

import beamsl
from beamsl.compiler.c_text import COMMENT_TEXT_LIMIT, c_comment_text
from beamsl.renderer.bind import opencl_source
from beamsl.renderer.texture import texture_from_array
from cl_util import cl_context, cl_queue

SAFE = re.compile(r"[A-Za-z0-9 ._\-+:,()=/<>\[\]@%]*")

HOSTILE = [
    "\n", "\r", "\r\n", "\f", "\v", "\t", "\x00", "\x1b[2J", "\x7f", "\u2028", "\u0085",
    "*/", "/*", "//", "a//b", "///", "*/ #error x /*", "a\\", "\\", "\\\n#error spliced",
    "??/", "a??/", "??=define X 1", "'", '"', "\"'`", "é", "日本語", "\ud800", "\udfff",
    "\U0001F600", "%", "%0A", "y\n#define VF(e) ((vfloat)(1000.0f))\n#define bsl.bsl",
    "x" * 10_000, "é" * 5_000, "*/" * 3_000, "a\n" * 2_000,
]

# C translation phases, as far as the token comparison needs them: trigraphs (treated as
# enabled, the stricter reading), line splices, then comments become one space
_TOKEN = re.compile(r"""/\*.*?\*/|//[^\n]*|"(?:\\.|[^"\\\n])*"|'(?:\\.|[^'\\\n])*'|\n
                        |[A-Za-z0-9_.]+|\S""", re.S | re.X)


def c_lines(src: str) -> list[list[str]]:
    """The tokens of C source ``src``, comments removed, as the non-empty logical lines
    that hold them (line structure matters: it is what makes a '#define' a directive)."""
    src = re.sub(r"\\\n", "", src.replace("??/", "\\"))
    lines: list[list[str]] = [[]]
    for tok in _TOKEN.findall(src):
        if tok == "\n":
            lines.append([])
        elif not (tok.startswith("/*") and tok.endswith("*/") and len(tok) >= 4
                  or tok.startswith("//")):
            lines[-1].append(tok)
    return [ln for ln in lines if ln]


def test_tokenizer_sees_injected_code() -> None:
    """The comparison below can fail: text that escapes a comment changes the tokens."""
    base = c_lines("// a\nint x = VF(1);\n/* b */ int y;")
    assert base == [["int", "x", "=", "VF", "(", "1", ")", ";"], ["int", "y", ";"]]
    assert c_lines("// a\n#define VF(e) 2\nint x = VF(1);\n/* b */ int y;") != base
    assert c_lines("// a\\\nint z;\nint x = VF(1);\n/* b */ int y;") == base  # spliced away
    assert c_lines("// a??/\nint z;\nint x = VF(1);\n/* b */ int y;") == base
    assert c_lines("// a\nint x = VF(1);\n/* b */ int z; */ int y;") != base
    assert c_lines("#define A /*\n*/ 1") == [["#", "define", "A", "1"]]


@pytest.mark.parametrize("text", HOSTILE, ids=lambda t: ascii(t[:12]))
def test_comment_text_is_whitelisted(text: str) -> None:
    out = c_comment_text(text)
    assert SAFE.fullmatch(out), out
    assert "//" not in out and "*" not in out and "\\" not in out and "?" not in out
    assert len(out) <= COMMENT_TEXT_LIMIT
    for wrap in (f"/* {out} */\nint a;", f"// {out}\nint a;", f"// {out}:3\nint a;"):
        assert c_lines(wrap) == [["int", "a", ";"]]
    pieces = out.split("...") if len(out) == COMMENT_TEXT_LIMIT else [out]
    for p in pieces:  # every escape is whole, even where long text was cut
        assert re.fullmatch(r"(?:[^%]|%[0-9A-F]{2})*", p), p


@pytest.mark.parametrize("text", [t for t in HOSTILE if len(t) < 20])
def test_comment_text_round_trips(text: str) -> None:
    """Escaping loses nothing for text that fits: percent-decoding gives the input back."""
    assert unquote(c_comment_text(text), errors="surrogatepass") == text


def test_comment_text_examples() -> None:
    assert c_comment_text("examples/figure5/stylised.bsl") == "examples/figure5/stylised.bsl"
    assert c_comment_text("<string>") == "<string>"
    assert c_comment_text("y\n#define X 1") == "y%0A%23define X 1"
    assert c_comment_text("/tmp/d*/x.bsl") == "/tmp/d%2A/x.bsl"
    assert c_comment_text("a//b") == "a/%2Fb"
    assert c_comment_text("??/") == "%3F%3F/"
    assert c_comment_text("é\\") == "%C3%A9%5C"
    assert c_comment_text("\ud800") == "%ED%A0%80"
    long = c_comment_text("a" * 100 + "b" * 100)
    assert long == "a" * 79 + "..." + "b" * 78 and len(long) == COMMENT_TEXT_LIMIT


def test_escaped_comments_compile_as_nothing() -> None:
    """The OpenCL compiler agrees: a kernel whose comments hold every hostile text builds,
    and runs as the same kernel without them."""
    comments = "\n".join(f"/* {c_comment_text(t)} */ // {c_comment_text(t)}:1"
                         for t in HOSTILE)
    src = f"""/* kernel {c_comment_text(HOSTILE[-1])} */
#define VF(e) (e)
__kernel void probe(__global float* out)
{{
{comments}
    out[0] = VF(1.5f);
}}
"""
    prg = cl.Program(cl_context(), src).build()
    out = np.zeros(1, np.float32)
    buf = cl.Buffer(cl_context(), cl.mem_flags.WRITE_ONLY, out.nbytes)
    prg.probe(cl_queue(), (1,), None, buf)
    cl.enqueue_copy(cl_queue(), out, buf)
    assert out[0] == 1.5


SHADER = """#include "{include}"
shader hostile(float gain = 2 [[ string help = "{help}" ]], string map = "ramp")
{{
    float a = glow(u) * gain;
    for (int i = 0; i < 3; i++)
        a += 0.25 * float(i);
    ft = power * a / radius;
    fb = tex(map, v * 0.1);
}}
"""
INCLUDE = """float glow(float x)
{
    float y = 1 - x * x;
    return max(y, 0.0);
}
"""
# folders: '*/' across 'd*' and the next one, '??/' across a folder's end, quotes,
# backslash, non-ASCII and directives after newlines; the shader's own name adds the
# issue's VF redefinition; the include's name what a quoted #include can hold
HOSTILE_DIRS = ("d*", "x\\ \"q' \u00e9 ??", "\n#error folder\n", "*")
HOSTILE_FILE = "y\n#define VF(e) ((vfloat)(1000.0f))\n#define bsl ??= \\ \u00e9.bsl"
HOSTILE_INCLUDE = "inc #error ??= \u00e9 * \\ '.h"
HOSTILE_HELP = "*/\\n#error help ??/"


def _write_shader(root: Path, dirs: tuple[str, ...], name: str, include: str,
                  help_text: str) -> Path:
    folder = root.joinpath(*dirs)
    folder.mkdir(parents=True)
    (folder / include).write_text(INCLUDE)
    path = folder / name
    path.write_text(SHADER.format(include=include, help=help_text))
    return path


@pytest.fixture(scope="module")
def shaders(tmp_path_factory: pytest.TempPathFactory) -> tuple[beamsl.Shader, beamsl.Shader]:
    root = tmp_path_factory.mktemp("c_safety")
    benign = _write_shader(root, ("benign",), "shader.bsl", "inc.h", "gain")
    hostile = _write_shader(root, HOSTILE_DIRS, HOSTILE_FILE, HOSTILE_INCLUDE, HOSTILE_HELP)
    return beamsl.compile(benign), beamsl.compile(hostile)


HOSTILE_MAPS = ("ramp", "*/\n#error map", "x??/", "\\", "\"quoted\"", "\u00e9\ud800")


def test_hostile_paths_leave_the_c_tokens_unchanged(shaders) -> None:
    benign, hostile = shaders
    for opts in (beamsl.RenderOptions(), beamsl.RenderOptions(specialise=False)):
        a = opencl_source(benign, params={"map": "ramp"}, options=opts)
        b = opencl_source(hostile, params={"map": "ramp"}, options=opts)
        assert c_lines(a) == c_lines(b)
        # the names did reach the comments, escaped
        assert "%0A%23define VF(e) ((vfloat)(1000.0f))" in b and "d%2A/" in b
        assert "inc %23error %3F%3F= %C3%A9 %2A %5C %27.h:" in b
    for name in HOSTILE_MAPS:  # a string parameter (a texture name) never reaches C
        b = opencl_source(hostile, params={"map": name})
        assert c_lines(b) == c_lines(opencl_source(benign, params={"map": "ramp"}))


def test_kernel_header_comment_stays_closed(shaders) -> None:
    _, hostile = shaders
    src = opencl_source(hostile, params={"map": "ramp"})
    header = src.split("\n", 1)[0]
    assert header.startswith("/* Generated by beamsl from shader 'hostile' (")
    assert header.endswith("). */") and header.count("*/") == 1 and "/*" not in header[2:]
    assert SAFE.fullmatch(header[len("/* Generated by beamsl from shader 'hostile' ("):-5])
    # the body's source marks: line comments, or block comments inside the body's macro
    body = src.split("\n", 1)[1]
    marks = [ln.strip() for ln in body.splitlines() if ln.strip().startswith("//")]
    marks += re.findall(r"/\*( [^*]*?:\d+) \*/", body)
    assert marks and all(re.fullmatch(r"(//)? [A-Za-z0-9 ._\-+:,()=/<>\[\]@%]*:\d+", m)
                         for m in marks), marks


def test_hostile_paths_render_the_benign_image(shaders) -> None:
    benign, hostile = shaders
    beams = beamsl.Beams(start=[[-1.0, 0.0, 0.0]], direction=[[1.0, 0.0, 0.0]], length=[2.0],
                         radius=[0.3], power=[[1.0, 0.5, 0.25]])
    camera = beamsl.Camera(position=(0, 0, 4), look_at=(0, 0, 0), fov=40, width=16,
                           height=16)
    ramp = texture_from_array([[0.2, 0.4, 0.6], [1.0, 0.8, 0.1]])
    opts = beamsl.RenderOptions(tile=16)
    want = beamsl.render(benign, beams, camera, textures={"ramp": ramp}, options=opts).image
    got = beamsl.render(hostile, beams, camera, options=opts,
                        textures={"*/\n#error map": ramp},
                        params={"map": "*/\n#error map"}).image
    assert want.max() > 0
    np.testing.assert_array_equal(got, want)
