"""``beamslc serve`` at the API level: the page, the parameter list, the websocket's edit
loop (an interactive change renders without a rebuild, a stale render is dropped), source
diagnostics, atomic saves, refused paths and the default bind (beamsl.io.serve)."""
from __future__ import annotations

import asyncio
import json
import logging
import os
import shutil
import struct
import subprocess
import sys
import time
from pathlib import Path
from typing import Any, Awaitable, Callable

import numpy as np
import pytest
from aiohttp import WSMsgType
from aiohttp.test_utils import TestClient, TestServer

from beamsl.base.diagnostics import BeamslError
from beamsl.base.images import read_image
from beamsl.io.scene import load_scene
from beamsl.io.serve import Session, create_app, encode_png, param_widget, with_params
from beamsl.renderer import opencl

ROOT = Path(__file__).resolve().parent.parent
FIGURE5 = ROOT / "examples" / "figure5"
BROKEN_LINE = 17  # `fb = noise(...)` in figure5's stylised.bsl


@pytest.fixture()
def scene_dir(tmp_path: Path) -> Path:
    d = tmp_path / "scene"
    shutil.copytree(FIGURE5, d)
    text = (d / "scene.json").read_text()
    # a small render: full 160x90, preview 40x22
    (d / "scene.json").write_text(text.replace('"width": 640, "height": 360',
                                               '"width": 160, "height": 90'))
    return d


def serve(session: Session, body: Callable[[TestClient], Awaitable[Any]]) -> Any:
    async def main() -> Any:
        async with TestClient(TestServer(create_app(session), host="127.0.0.1",
                                         port=0)) as client:
            return await body(client)
    return asyncio.run(main())


async def receive(ws: Any, timeout: float = 30.0) -> tuple[str, Any]:
    """("json", message) or ("image", (header, png bytes))."""
    msg = await ws.receive(timeout=timeout)
    if msg.type == WSMsgType.BINARY:
        n = struct.unpack(">I", msg.data[:4])[0]
        return "image", (json.loads(msg.data[4:4 + n]), msg.data[4 + n:])
    assert msg.type == WSMsgType.TEXT, msg
    return "json", json.loads(msg.data)


async def images(ws: Any, levels: tuple[str, ...] = ("preview", "full")
                 ) -> list[tuple[dict, bytes]]:
    out = []
    while len(out) < len(levels):
        kind, data = await receive(ws)
        if kind == "image":
            out.append(data)
        else:
            assert data["type"] != "error", data
    assert [h["level"] for h, _ in out] == list(levels)
    return out


def pixels(png: bytes, tmp: Path) -> np.ndarray:
    """Decode with OpenImageIO (linear values)."""
    f = tmp / f"img{time.perf_counter_ns()}.png"
    f.write_bytes(png)
    return read_image(f)


def test_page_assets_and_state(scene_dir: Path) -> None:
    session = Session(scene_dir / "scene.json", preview_budget_s=None)

    async def body(client: TestClient) -> None:
        r = await client.get("/")
        html = await r.text()
        assert r.status == 200 and "/assets/app.js" in html and 'id="source"' in html
        assert "default-src 'none'" in r.headers["Content-Security-Policy"]
        for name, kind in (("app.js", "text/javascript"), ("style.css", "text/css")):
            r = await client.get(f"/assets/{name}")
            assert r.status == 200 and r.headers["Content-Type"].startswith(kind)
            assert len(await r.read()) > 500
        assert (await client.get("/assets/nothing.js")).status == 404
        st = await (await client.get("/api/state")).json()
        assert st["scene"] == "scene.json" and st["shader_file"] == "stylised.bsl"
        assert st["source"] == (scene_dir / "stylised.bsl").read_text()
        assert st["size"] == [160, 90] and st["source_ok"] and st["compiles"] == 1
        params = {p["name"]: p for p in st["params"]}
        assert list(params) == ["rings", "noise_scale", "gain"]
        gain = params["gain"]
        assert gain["interactive"] and gain["widget"] == "slider"
        assert (gain["min"], gain["max"], gain["step"], gain["value"]) == (0, 20, 0.1, 6)
        assert gain["help"] == "overall gain" and gain["line"] == 11
        assert not params["rings"]["interactive"] and params["rings"]["max"] == 20

    serve(session, body)


def test_widgets_follow_types_and_metadata(tmp_path: Path) -> None:
    src = tmp_path / "t.bsl"
    src.write_text("""shader t(
    float gain = 2 [[ interactive ]],
    color tint = color(1, 0.5, 0.25) [[ string help = "hue", interactive ]],
    int mode = 1 [[ int min = 0, int max = 1 ]],
    bool on = true,
    int count = 3 [[ int max = 9 ]],
    vector wind = vector(0, 1, 0),
    float k = -0.5,
)
{
    ft = gain * tint * ft * (on ? 1 : 0) * (mode + count + k + wind.y);
}
""")
    scene = json.loads((FIGURE5 / "scene.json").read_text())
    scene.update(shader="t.bsl", params={"tint": [0.2, 0.4, 0.6]})
    scene["camera"].update(width=32, height=18)
    (tmp_path / "scene.json").write_text(json.dumps(scene))
    got = {p["name"]: p for p in Session(tmp_path / "scene.json").param_list()}
    assert got["gain"]["widget"] == "slider" and (got["gain"]["min"], got["gain"]["max"]) == (0, 4)
    assert got["tint"]["widget"] == "color" and got["tint"]["value"] == [0.2, 0.4, 0.6]
    assert got["tint"]["help"] == "hue" and got["tint"]["interactive"]
    assert got["mode"]["widget"] == "checkbox" and got["on"]["widget"] == "checkbox"
    assert got["on"]["value"] is True
    assert got["count"]["widget"] == "slider" and got["count"]["step"] == 1
    assert (got["count"]["min"], got["count"]["max"]) == (0, 9)
    assert got["wind"]["widget"] == "vector" and got["wind"]["value"] == [0, 1, 0]
    assert got["k"]["widget"] == "slider" and got["k"]["min"] == -1 and got["k"]["max"] == 1
    assert param_widget("s", "string", "ramp.png", {}, False, 1)["widget"] == "text"
    assert param_widget("b", "float", 0.0, {"widget": "checkBox"}, False, 1)["widget"] == \
        "checkbox"


def test_interactive_slider_renders_without_a_rebuild(scene_dir: Path, tmp_path: Path) -> None:
    session = Session(scene_dir / "scene.json", preview_budget_s=None)

    async def body(client: TestClient) -> None:
        ws = await client.ws_connect("/ws")
        await ws.send_json({"type": "render"})
        (h0, p0), (h1, png1) = await images(ws)
        assert (h0["width"], h0["height"], h1["width"], h1["height"]) == (40, 22, 160, 90)
        builds, compiles, programs = session.builds, session.compiles, set(opencl._PROGRAMS)
        assert builds == 1 and compiles == 1

        await ws.send_json({"type": "params", "values": {"gain": 12}})
        kind, msg = await receive(ws)
        assert (kind, msg) == ("json", {"type": "params", "recompiles": False})
        (h2, _), (h3, png3) = await images(ws)
        assert not h2["built"] and not h3["built"]
        assert (session.builds, session.compiles) == (builds, compiles)
        assert set(opencl._PROGRAMS) == programs  # no OpenCL program built either
        a, b = pixels(png1, tmp_path), pixels(png3, tmp_path)
        assert b.mean() > 1.2 * a.mean()  # gain 6 -> 12 brightens (clamped at 1)

        await ws.send_json({"type": "params", "values": {"rings": 9}})
        assert (await receive(ws))[1] == {"type": "params", "recompiles": True}
        (h4, _), (h5, png5) = await images(ws)
        assert h4["built"] and session.builds == builds + 1
        assert not np.array_equal(pixels(png5, tmp_path), b)

        await ws.send_json({"type": "params", "values": {"gain": "loud"}})
        kind, msg = await receive(ws)
        assert msg["type"] == "error" and msg["message"].startswith("error: params.gain:")
        assert session.params["gain"] == 12
        await ws.close()

    serve(session, body)


def test_a_stale_render_is_dropped(scene_dir: Path) -> None:
    session = Session(scene_dir / "scene.json", preview_budget_s=None)

    async def body(client: TestClient) -> list[tuple[dict, bytes]]:
        ws = await client.ws_connect("/ws")
        await ws.send_json({"type": "render"})
        await images(ws)
        for i in range(12):  # faster than renders finish
            await ws.send_json({"type": "params", "values": {"gain": 1.0 + i}})
        got: list[tuple[dict, bytes]] = []
        while True:
            try:
                kind, data = await receive(ws, timeout=1.5)
            except asyncio.TimeoutError:
                break
            if kind == "image":
                got.append(data)
        await ws.close()
        return got

    got = serve(session, body)
    full = [h for h, _ in got if h["level"] == "full"]
    assert 1 <= len(full) < 12  # renders for superseded edits were dropped or never run
    assert got[-1][0]["level"] == "full"
    expect = session.render(session.snapshot(), "full").png  # gain 12, the last value
    assert got[-1][1] == expect and session.params["gain"] == 12.0


def test_source_error_keeps_the_text_and_the_fix_renders(scene_dir: Path) -> None:
    session = Session(scene_dir / "scene.json", preview_budget_s=None)
    good = session.source
    bad = good.replace("noise(v", "nois(v")

    async def body(client: TestClient) -> None:
        ws = await client.ws_connect("/ws")
        await ws.send_json({"type": "source", "text": bad})
        kind, msg = await receive(ws)
        assert msg["type"] == "compiled" and msg["ok"] is False
        err = next(d for d in msg["diagnostics"] if d["severity"] == "error")
        assert (err["line"], err["col"]) == (BROKEN_LINE, 10)
        assert err["file"] == "stylised.bsl"  # as the scene names it
        assert err["text"].startswith(f"stylised.bsl:{BROKEN_LINE}:10: error[E101]: "
                                      "unknown function 'nois'\n")
        assert "fb = nois(v" in err["text"] and "^~~~" in err["text"]
        assert "Traceback" not in json.dumps(msg)
        st = await (await client.get("/api/state")).json()
        assert st["source"] == bad and not st["source_ok"]  # the text is kept
        # a parameter edit still renders, with the last good shader
        await ws.send_json({"type": "params", "values": {"gain": 3}})
        await receive(ws)
        await images(ws)
        await ws.send_json({"type": "save"})
        kind, msg = await receive(ws)
        assert msg["type"] == "error" and "not saved: the shader has errors" in msg["message"]
        assert msg["diagnostics"][0]["line"] == BROKEN_LINE
        assert (scene_dir / "stylised.bsl").read_text() == good

        await ws.send_json({"type": "source", "text": good + "// fixed\n"})
        kind, msg = await receive(ws)
        assert msg["type"] == "compiled" and msg["ok"] and not any(
            d["severity"] == "error" for d in msg["diagnostics"])
        (h, _), (h2, png) = await images(ws)
        assert h2["compiles"] == 3 and len(png) > 100
        await ws.close()

    serve(session, body)


def test_save_writes_both_files_atomically_and_round_trips(scene_dir: Path,
                                                           monkeypatch) -> None:
    scene_file, shader_file = scene_dir / "scene.json", scene_dir / "stylised.bsl"
    before = scene_file.read_text()
    session = Session(scene_file, preview_budget_s=None)
    edited = session.source.replace("overall gain", "overall brightness")

    async def body(client: TestClient) -> None:
        ws = await client.ws_connect("/ws")
        await ws.send_json({"type": "params", "values": {"gain": 9.5, "rings": 7}})
        await receive(ws)
        await images(ws)
        await ws.send_json({"type": "source", "text": edited})
        await receive(ws)
        await images(ws)
        await ws.send_json({"type": "save"})
        kind, msg = await receive(ws)
        assert msg == {"type": "saved", "files": ["stylised.bsl", "scene.json"]}
        await ws.close()

    serve(session, body)
    assert shader_file.read_text() == edited
    after = scene_file.read_text()
    # the rest of the scene file is kept byte for byte: params go in after "shader"
    assert after == before.replace('"shader": "stylised.bsl",',
                                   '"shader": "stylised.bsl",\n  "params": '
                                   '{"gain": 9.5, "rings": 7},')
    loaded = load_scene(scene_file)
    assert loaded.params == {"gain": 9.5, "rings": 7}
    assert [p.metadata.get("help") for p in loaded.shader.params][-1] == "overall brightness"
    assert sorted(p.name for p in scene_dir.iterdir()) == ["scene.json", "stylised.bsl"]

    # a second save replaces the params in place; a failed write leaves both files as
    # they were and no temporary behind
    session.set_params({"gain": 4})
    session.save()
    assert json.loads(scene_file.read_text())["params"] == {"gain": 4, "rings": 7}
    kept = scene_file.read_bytes(), shader_file.read_bytes()
    session.set_params({"gain": 5})
    session.source += "// more\n"

    def fail(src: Any, dst: Any) -> None:
        raise OSError(28, "No space left on device")
    monkeypatch.setattr(os, "replace", fail)
    with pytest.raises(BeamslError, match="No space left on device"):
        session.save()
    monkeypatch.undo()
    assert (scene_file.read_bytes(), shader_file.read_bytes()) == kept
    assert sorted(p.name for p in scene_dir.iterdir()) == ["scene.json", "stylised.bsl"]


def test_with_params_edits_only_the_params() -> None:
    text = '{\n  "shader": "a.bsl",\n  "camera": {"fov": 45},  "params" : {"x": 1} \n}\n'
    out = with_params(text, {"x": 2, "c": [1, 0.5, 0]}, "s.json")
    assert out == '{\n  "shader": "a.bsl",\n  "camera": {"fov": 45},  "params" : ' \
                  '{"x": 2, "c": [1, 0.5, 0]} \n}\n'
    one_line = '{"shader": "a.bsl", "camera": {}}'
    assert with_params(one_line, {"g": 1}, "s") == '{"shader": "a.bsl", "params": {"g": 1}, ' \
                                                   '"camera": {}}'
    assert with_params(one_line, {}, "s") == one_line
    with pytest.raises(BeamslError, match="not valid JSON"):
        with_params('{"shader": "a.bsl",', {"g": 1}, "s")


async def _raw_get(port: int, target: str, host: str = "127.0.0.1") -> int:
    """The status of a GET sent byte for byte as given (clients normalise paths)."""
    reader, writer = await asyncio.open_connection("127.0.0.1", port)
    writer.write(f"GET {target} HTTP/1.1\r\nHost: {host}:{port}\r\nConnection: close\r\n\r\n"
                 .encode())
    await writer.drain()
    line = await reader.readline()
    writer.close()
    return int(line.split()[1])


def test_paths_outside_the_scene_are_refused(scene_dir: Path, tmp_path: Path) -> None:
    secret = tmp_path / "secret.txt"
    secret.write_text("secret")
    (scene_dir / "link.bsl").symlink_to(secret)
    (scene_dir / "notes.txt").write_text("not one of the scene's files")
    session = Session(scene_dir / "scene.json", preview_budget_s=None)

    async def body(client: TestClient) -> None:
        port = client.server.port
        assert await _raw_get(port, "/files/stylised.bsl") == 200
        assert await _raw_get(port, "/files/scene.json") == 200
        refused = ["/files/../secret.txt", "/files/../../etc/passwd",
                   "/files/%2e%2e/secret.txt", "/files/%2E%2E%2Fsecret.txt",
                   "/files/..%2f..%2fetc%2fpasswd", "/files//etc/passwd",
                   "/files/%2Fetc%2Fpasswd", f"/files/{secret}", "/files/link.bsl",
                   "/files/notes.txt", "/files/./../scene/../secret.txt",
                   "/files/stylised.bsl%00.txt", "/files/..\\secret.txt",
                   "/assets/..%2fapp.js", "/assets/%2e%2e%2f%2e%2e%2fio%2fserve.py",
                   "/../../etc/passwd", "/files/"]
        for target in refused:
            status = await _raw_get(port, target)
            assert status in (400, 403, 404), (target, status)
        r = await client.get("/files/stylised.bsl")
        assert await r.text() == (scene_dir / "stylised.bsl").read_text()
        # another site's page, or a DNS name rebound to this machine
        assert await _raw_get(port, "/api/state", host="evil.example") == 403
        r = await client.get("/ws", headers={"Origin": "http://evil.example",
                                             "Connection": "Upgrade", "Upgrade": "websocket",
                                             "Sec-WebSocket-Version": "13",
                                             "Sec-WebSocket-Key": "dGhlIHNhbXBsZSBub25jZQ=="})
        assert r.status == 403
        ws = await client.ws_connect("/ws", headers={"Origin": f"http://127.0.0.1:{port}"})
        await ws.close()

    serve(session, body)


def test_unexpected_errors_become_one_short_line(scene_dir: Path, monkeypatch,
                                                  caplog) -> None:
    session = Session(scene_dir / "scene.json", preview_budget_s=None)

    def broken(*a: Any) -> Any:
        raise RuntimeError("boom in the renderer")
    monkeypatch.setattr(session, "render", broken)
    monkeypatch.setattr(session, "state", broken)

    async def body(client: TestClient) -> None:
        r = await client.get("/api/state")
        assert r.status == 500
        assert await r.json() == {"error": "internal error (see the server's log)"}
        ws = await client.ws_connect("/ws")
        await ws.send_json({"type": "render"})
        kind, msg = await receive(ws)
        assert msg["type"] == "error" and msg["message"].startswith("internal error while "
                                                                    "rendering")
        await ws.send_str("not json")
        assert (await receive(ws))[1]["message"] == "error: a message is one JSON object"
        await ws.send_json({"type": "explode"})
        assert "unknown message type" in (await receive(ws))[1]["message"]
        await ws.close()

    with caplog.at_level(logging.ERROR, logger="beamsl.serve"):
        serve(session, body)
    assert "boom in the renderer" in caplog.text  # the detail goes to the log only


def test_png_encoding_matches_the_image_writer(tmp_path: Path) -> None:
    rng = np.random.default_rng(1)
    img = (rng.random((7, 5, 3)) * 1.2).astype(np.float32)
    back = pixels(encode_png(img), tmp_path)
    from beamsl.base.images import write_image
    write_image(tmp_path / "ref.png", img)
    assert np.array_equal(back, read_image(tmp_path / "ref.png"))


def test_cli_binds_to_localhost_by_default(scene_dir: Path) -> None:
    from beamsl.cli import _parser
    args = _parser().parse_args(["serve", "s.json"])
    assert (args.host, args.port, args.no_open) == ("127.0.0.1", 0, False)
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.Popen([sys.executable, "-m", "beamsl.cli", "serve",
                             str(scene_dir / "scene.json"), "--no-open", "--size", "32x18"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    try:
        line = proc.stdout.readline()  # type: ignore[union-attr]
        assert "http://127.0.0.1:" in line, line + proc.stderr.read()  # type: ignore[union-attr]
        url = line.split(" at ")[1].split()[0]
        import urllib.request
        with urllib.request.urlopen(url + "api/state", timeout=30) as r:
            assert json.load(r)["size"] == [32, 18]
    finally:
        proc.terminate()
        proc.wait(timeout=30)
    bad = subprocess.run([sys.executable, "-m", "beamsl.cli", "serve", "nowhere.json",
                          "--port", "70000"], capture_output=True, text=True, env=env,
                         timeout=60)
    assert bad.returncode == 1 and "--port: needs 0" in bad.stderr
    assert "Traceback" not in bad.stderr
    missing = subprocess.run([sys.executable, "-m", "beamsl.cli", "serve", "nowhere.json",
                              "--no-open"], capture_output=True, text=True, env=env,
                             timeout=60)
    assert missing.returncode == 1 and "nowhere.json" in missing.stderr
    assert "Traceback" not in missing.stderr
