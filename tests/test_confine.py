"""Reading user-named files: the confined mode, size caps, files that are not regular files,
and source text that is not text.  Cases that could hang (FIFOs, /dev/zero) run in a
subprocess with a timeout."""
from __future__ import annotations

import io
import json
import os
import struct
import subprocess
import sys
import textwrap
import tracemalloc
import zipfile
import zlib
from pathlib import Path

import numpy as np
import pytest

import beamsl
import beamsl.base.images
from beamsl.renderer.beams import load_beams
from beamsl.base.diagnostics import BeamslError, CompileError, diagnostics_json
from beamsl.base.images import read_image, write_image
from beamsl.base.inputs import (MAX_BEAM_ARRAY_BYTES, MAX_BEAM_ARRAYS, MAX_SOURCE_BYTES,
                           MAX_TOTAL_SOURCE_BYTES, UNCONFINED, FileAccess, read_limited)
from beamsl.base.paths import STDLIB_DIR
from beamsl.renderer.bind import resolve_textures

SECRET = "TOPSECRET-7f3a9c"
MAIN = "shader s() { ft = 1; }\n"


@pytest.fixture
def tree(tmp_path: Path) -> dict[str, Path]:
    """A project folder (the allowed root) beside an outside folder holding a secret."""
    proj, outside = tmp_path / "proj", tmp_path / "outside"
    (proj / "lib").mkdir(parents=True)
    outside.mkdir()
    (outside / "secret.bsl").write_text(f"{SECRET}: x:0:0 {SECRET}\n")
    (proj / "lib" / "util.bsl").write_text("#pragma once\nfloat twice(float x) { return 2 * x; }\n")
    (proj / "common.bsl").write_text("float half_of(float x) { return x / 2; }\n")
    return {"proj": proj, "outside": outside, "secret": outside / "secret.bsl"}


def refused(source: str | Path, **kw) -> CompileError:
    with pytest.raises(CompileError) as info:
        beamsl.compile(source, **kw)
    exc = info.value
    shown = exc.format() + diagnostics_json(exc.diagnostics) + str(exc)
    assert SECRET not in shown and "x:0:0" not in shown
    return exc


def write_main(proj: Path, include_line: str) -> Path:
    path = proj / "main.bsl"
    path.write_text(f"// shader\n  {include_line}\n{MAIN}")
    return path


# ---------------------------------------------------------------- confined includes


@pytest.mark.parametrize("target", ["secret", "passwd"])
def test_absolute_include_is_refused_at_its_line_and_column(tree, target) -> None:
    name = str(tree["secret"]) if target == "secret" else "/etc/passwd"
    main = write_main(tree["proj"], f'#include "{name}"')
    exc = refused(main, access=FileAccess.confined_to(tree["proj"]))
    (d,) = exc.diagnostics
    assert d.code == "E044" and "absolute paths are refused" in d.message and name in d.message
    assert (d.span.file, d.span.line, d.span.col) == (str(main), 2, 12)
    assert exc.format().splitlines()[1] == f'    #include "{name}"'  # the includer's line


def test_dotdot_escape_and_symlink_out_are_refused(tree) -> None:
    proj = tree["proj"]
    access = FileAccess.confined_to(proj)
    main = write_main(proj, '#include "../outside/secret.bsl"')
    (d,) = refused(main, access=access).diagnostics
    assert d.code == "E044" and "outside the folders" in d.message
    assert (d.span.line, d.span.col) == (2, 12)
    (proj / "lib" / "link.bsl").symlink_to(tree["secret"])
    main = write_main(proj, '#include "lib/link.bsl"')
    (d,) = refused(main, access=access).diagnostics
    assert d.code == "E044" and "'lib/link.bsl'" in d.message
    assert (d.span.line, d.span.col) == (2, 12)
    # a linked folder leading outside is no way round either
    (proj / "out").symlink_to(tree["outside"], target_is_directory=True)
    main = write_main(proj, '#include "out/secret.bsl"')
    assert [d.code for d in refused(main, access=access).diagnostics] == ["E044"]
    # unconfined, the same include is read (and is no shader)
    with pytest.raises(CompileError) as info:
        beamsl.compile(main)
    assert info.value.diagnostics[0].span.file.endswith("secret.bsl")


def test_includes_inside_the_roots_still_work(tree) -> None:
    proj = tree["proj"]
    (proj / "sub").mkdir()
    main = proj / "sub" / "main.bsl"
    main.write_text('#include "../lib/util.bsl"\n#include "../common.bsl"\n'
                    '#include "physical.bsl"\n#include <lib/util.bsl>\n'
                    "shader s() { ft = color(twice(half_of(u))); }\n")
    sh = beamsl.compile(main, include=[proj], access=FileAccess.confined_to(proj))
    files = {Path(f).name for f in sh.program.files}
    assert {"util.bsl", "common.bsl", "physical.bsl", "main.bsl"} <= files
    # the link inside the root to a file inside the root is fine
    (proj / "lib" / "alias.bsl").symlink_to(proj / "common.bsl")
    main.write_text('#include "../lib/alias.bsl"\nshader s() { ft = color(half_of(u)); }\n')
    assert beamsl.compile(main, access=FileAccess.confined_to(proj)).name == "s"


def test_shader_and_include_folders_outside_are_refused(tree) -> None:
    access = FileAccess.confined_to(tree["proj"])
    (d,) = refused(tree["secret"], access=access).diagnostics
    assert d.code == "E044" and "outside the folders" in d.message
    main = write_main(tree["proj"], "")
    (d,) = refused(main, include=[tree["outside"]], access=access).diagnostics
    assert d.code == "E044" and "include folder" in d.message
    # source text: a quoted include searches the working folder first, outside here; the
    # refusal does not depend on whether the file exists there
    for name in ("secret.bsl", "no-such-file.bsl"):
        exc = refused(f'#include "{name}"\n' + MAIN, include=[tree["proj"]], access=access)
        assert [d.code for d in exc.diagnostics] == ["E044"]
    # an include found in an allowed folder after a refused one is used
    sh = beamsl.compile('#include "common.bsl"\nshader s() { ft = color(half_of(u)); }',
                        include=[tree["proj"]], access=access)
    assert any(f.endswith("common.bsl") for f in sh.program.files)


def test_unconfined_and_confined_agree_inside_the_roots(tree) -> None:
    main = write_main(tree["proj"], '#include "lib/util.bsl"')
    a = beamsl.compile(main)
    b = beamsl.compile(main, access=FileAccess.confined_to(tree["proj"]))
    assert a.source_hash == b.source_hash and a.info()["files"][-1] == b.info()["files"][-1]


def test_file_access_resolve() -> None:
    root = Path(__file__).parent
    access = FileAccess.confined_to(root)
    assert access.roots == (root.resolve(), STDLIB_DIR.resolve())
    assert access.resolve("x/../y.bsl", root, "shader") == root.resolve() / "y.bsl"
    for ref, message in [("/etc/passwd", "absolute paths are refused"),
                         ("../../x", "outside the folders"), ("a\0b", "outside the folders")]:
        with pytest.raises(BeamslError, match=message) as info:
            access.resolve(ref, root, "shader", "scene.json")
        assert info.value.where == "scene.json"
    with pytest.raises(BeamslError, match="U\\+000A"):
        access.resolve("x/../../\n/evil", root, "shader")
    assert UNCONFINED.resolve("/etc/x", root, "t") == Path("/etc/x")
    assert UNCONFINED.resolve("x", root, "t") == root / "x"


# ---------------------------------------------------------------- textures


def _texture_shader(tmp: Path) -> beamsl.Shader:
    return beamsl.compile('shader t(string map = "ramp.exr") { fb = tex(map, u); }',
                          filename=str(tmp / "t.bsl"))


def test_textures_outside_are_refused(tree, monkeypatch) -> None:
    proj, outside = tree["proj"], tree["outside"]
    for folder in (proj, outside):
        write_image(folder / "ramp.exr", np.full((1, 4, 3), 0.5, np.float32))
    sh = _texture_shader(proj)
    access = FileAccess.confined_to(proj)
    monkeypatch.chdir(outside)  # a name not listed is no longer read from the working folder
    got = resolve_textures(sh, None, {"map": "ramp.exr"}, access=access, base_dir=proj)
    assert got["ramp.exr"].texture.path == str((proj / "ramp.exr").resolve())
    for name, message in [("../outside/ramp.exr", "outside the folders"),
                          (str(outside / "ramp.exr"), "absolute paths are refused")]:
        with pytest.raises(BeamslError, match=message) as info:
            resolve_textures(sh, None, {"map": name}, access=access, base_dir=proj)
        assert info.value.message.startswith(f"texture '{name}': ")
        assert info.value.where == str(proj / "t.bsl")
    with pytest.raises(BeamslError, match="outside the folders"):
        resolve_textures(sh, {"ramp.exr": str(outside / "ramp.exr")}, {"map": "ramp.exr"},
                         access=access, base_dir=proj)
    (proj / "link.exr").symlink_to(outside / "ramp.exr")
    with pytest.raises(BeamslError, match="outside the folders"):
        resolve_textures(sh, None, {"map": "link.exr"}, access=access, base_dir=proj)
    # unconfined and without a base folder: the working folder, as before
    assert resolve_textures(sh, None, {"map": "ramp.exr"})["ramp.exr"].texture.path == "ramp.exr"


def _png_header_only(path: Path, width: int, height: int) -> None:
    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(
            ">I", zlib.crc32(kind + data))
    ihdr = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)
    path.write_bytes(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr)
                     + chunk(b"IDAT", zlib.compress(b"\0" * 16)) + chunk(b"IEND", b""))


def test_an_image_declaring_huge_pixels_is_refused_from_its_header(tmp_path, monkeypatch) -> None:
    path = tmp_path / "huge.png"
    _png_header_only(path, 65535, 65535)
    tracemalloc.start()
    try:
        with pytest.raises(BeamslError, match=r"cannot read image|too large") as info:
            read_image(path)  # OIIO's PNG reader has a guard of its own
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert info.value.where == str(path) and peak < 64 << 20
    # beamsl's cap, for every format, from the header's size
    write_image(tmp_path / "d.exr", np.ones((4, 8, 3), np.float32), dtype="float")
    monkeypatch.setattr(beamsl.base.images, "MAX_IMAGE_PIXEL_BYTES", 8 * 4 * 3 * 4 - 1)
    with pytest.raises(BeamslError, match=r"too large: 8 x 4, 3 channels take more than "
                                          r"383 bytes as float32"):
        read_image(tmp_path / "d.exr")


# ---------------------------------------------------------------- sizes and odd files


def test_sources_over_the_cap_are_refused(tree) -> None:
    big = tree["proj"] / "big.bsl"
    big.write_bytes(b"// " + b"x" * MAX_SOURCE_BYTES + b"\n")
    (d,) = refused(big).diagnostics
    assert d.code == "E043" and "too large" in d.message and "1 MiB" in d.message
    main = write_main(tree["proj"], '#include "big.bsl"')
    (d,) = refused(main).diagnostics
    assert d.code == "E043" and "too large" in d.message and (d.span.line, d.span.col) == (2, 12)
    with pytest.raises(BeamslError, match="over the limit of 10 bytes") as info:
        read_limited(main, 10, "scene file")
    assert info.value.where == str(main)
    (d,) = refused(big.read_text() + MAIN).diagnostics  # source text, too
    assert d.code == "E043" and "'<string>' is too large" in d.message


def test_text_included_over_and_over_is_bounded(tree) -> None:
    lib = tree["proj"] / "lib.bsl"
    lib.write_text(("// " + "x" * 61 + "\n") * 10_000)  # 640 000 characters, no guard
    n = MAX_TOTAL_SOURCE_BYTES // 640_000 + 1
    main = tree["proj"] / "main.bsl"
    main.write_text('#include "lib.bsl"\n' * n + MAIN)
    (d,) = refused(main).diagnostics
    assert d.code == "E032" and "more than 4 MiB of source text" in d.message
    assert d.span.line == n


def test_directories_are_refused(tmp_path) -> None:
    (d,) = refused(tmp_path).diagnostics
    assert d.code == "E043" and "is a directory" in d.message
    with pytest.raises(BeamslError, match="is a directory"):
        load_beams(tmp_path)


def test_binary_sources_are_refused_without_quoting_them(tree) -> None:
    (tree["proj"] / "bin.bsl").write_bytes(f"{SECRET} = 1;\nint\0 y;\n".encode())
    main = write_main(tree["proj"], '#include "bin.bsl"')
    (d,) = refused(main).diagnostics
    assert d.code == "E001" and "not a text file: a NUL byte at offset" in d.message
    assert "(line 2, column 4)" in d.message and d.notes[0].span.line == 2


HANG_PRONE = """
import json, os, sys
from pathlib import Path
import beamsl
from beamsl.base.diagnostics import BeamslError, CompileError
from beamsl.base.inputs import FileAccess
from beamsl.renderer.beams import load_beams
from beamsl.renderer.texture import load_texture
tmp = Path(sys.argv[1])
fifo = tmp / "pipe.bsl"
os.mkfifo(fifo)
(tmp / "main.bsl").write_text('#include "pipe.bsl"\\nshader s() { ft = 1; }\\n')
def run(f):
    try:
        f()
    except CompileError as e:
        d = e.diagnostics[0]
        return [d.code, d.message, d.span.line, d.span.col]
    except BeamslError as e:
        return ["BeamslError", e.message, e.where]
    return ["no error"]
print(json.dumps({
    "dev_zero": run(lambda: beamsl.compile(Path("/dev/zero"))),
    "fifo_shader": run(lambda: beamsl.compile(fifo)),
    "fifo_include": run(lambda: beamsl.compile(tmp / "main.bsl",
                                               access=FileAccess.confined_to(tmp))),
    "fifo_beams": run(lambda: load_beams(fifo)),
    "fifo_texture": run(lambda: load_texture(fifo)),
    "dev_zero_beams": run(lambda: load_beams("/dev/zero")),
}))
"""


def test_endless_files_and_fifos_fail_fast(tmp_path) -> None:
    proc = subprocess.run([sys.executable, "-c", HANG_PRONE, str(tmp_path)], timeout=30,
                          capture_output=True, text=True, cwd=Path(__file__).parent.parent)
    assert proc.returncode == 0, proc.stderr
    got = json.loads(proc.stdout)
    fifo = "a named pipe (FIFO), not a regular file"
    assert got["dev_zero"][:1] == ["E043"] and "a character device" in got["dev_zero"][1]
    assert got["fifo_shader"][0] == "E043" and fifo in got["fifo_shader"][1]
    assert got["fifo_include"] == ["E043", f"cannot read include file '{tmp_path}/pipe.bsl': "
                                   f"it is {fifo}", 1, 10]
    assert got["fifo_beams"] == ["BeamslError", f"cannot read beam file: it is {fifo}",
                                 str(tmp_path / "pipe.bsl")]
    assert got["fifo_texture"][0] == "BeamslError" and fifo in got["fifo_texture"][1]
    assert "a character device" in got["dev_zero_beams"][1]


# ---------------------------------------------------------------- beam files


def _npz(path: Path, members: dict[str, bytes]) -> Path:
    with zipfile.ZipFile(path, "w") as z:
        for name, data in members.items():
            z.writestr(name, data)
    return path


def _npy_header(shape: tuple[int, ...], descr: str = "<f4") -> bytes:
    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(buf, {"descr": descr, "fortran_order": False,
                                               "shape": shape})
    return buf.getvalue()


def test_a_beam_file_declaring_huge_arrays_is_refused_before_allocating(tmp_path) -> None:
    n = MAX_BEAM_ARRAY_BYTES // 12 + 1  # float32 (n, 3): just over the cap, data absent
    path = _npz(tmp_path / "bomb.npz", {"format.npy": _npy_header((), "<U14"),
                                        "start.npy": _npy_header((n, 3))})
    tracemalloc.start()
    try:
        with pytest.raises(BeamslError, match=r"key 'start': the arrays would take more than "
                                              r"4 GiB") as info:
            load_beams(path)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert info.value.where == str(path) and peak < 64 << 20


def test_beam_files_with_odd_members_are_refused(tmp_path) -> None:
    raw = _npz(tmp_path / "raw.npz", {"start": b"\0" * 1000})
    with pytest.raises(BeamslError, match="key 'start' cannot be read"):
        load_beams(raw)
    many = _npz(tmp_path / "many.npz", {f"attr_{k}.npy": b"" for k in range(MAX_BEAM_ARRAYS + 1)})
    with pytest.raises(BeamslError, match=f"the limit is {MAX_BEAM_ARRAYS}"):
        load_beams(many)
    npy = tmp_path / "bare.npz"
    npy.write_bytes(_npy_header((10 ** 12,)))  # a bare .npy is never handed to np.load
    with pytest.raises(BeamslError, match="expected an .npz archive"):
        load_beams(npy)


# ---------------------------------------------------------------- text that is not text


@pytest.mark.parametrize("source, line, col", [
    ("shader s() { ft = 1; } // \ud800", 1, 27),
    ("shader s() {\n  ft = 1; // \udc80\n}\n", 2, 14),
    ("// a\r\n// b\x0c\udfff\nshader s() { ft = 1; }\n", 3, 1),
])
def test_lone_surrogates_are_refused_at_their_position(source, line, col) -> None:
    exc = refused(source)
    (d,) = exc.diagnostics
    assert d.code == "E001" and "lone surrogate" in d.message
    assert (d.span.line, d.span.col) == (line, col) and f"(line {line}, column {col})" in d.message
    exc.format().encode("utf-8")  # printable: no surrogate reaches the message


def test_a_define_with_a_lone_surrogate_is_refused() -> None:
    exc = refused(MAIN, defines={"X": "1\ud800"})
    assert [d.code for d in exc.diagnostics] == ["E036"]
    exc.format().encode("utf-8")


def test_a_read_error_after_the_checks_names_the_file() -> None:
    # /proc/self/mem passes as a regular file of size 0; reading it fails with EIO
    with pytest.raises(BeamslError) as info:
        beamsl.load_beams("/proc/self/mem")
    assert info.value.where == "/proc/self/mem" and "Input/output error" in info.value.message


def test_an_npz_with_an_unknown_compression_method_is_refused(tmp_path) -> None:
    path = tmp_path / "odd.npz"
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as z:
        z.writestr("format.npy", b"\x93NUMPY")
    data = bytearray(buf.getvalue())
    for sig, at in ((b"PK\x03\x04", 8), (b"PK\x01\x02", 10)):  # local and central headers
        i = data.find(sig)
        data[i + at:i + at + 2] = struct.pack("<H", 99)  # compression method 99
    path.write_bytes(bytes(data))
    with pytest.raises(BeamslError) as info:
        beamsl.load_beams(path)
    assert info.value.where == str(path)
    assert "compression method is not supported" in info.value.message
