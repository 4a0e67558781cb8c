"""Latency of the live preview page (``beamslc serve``), measured as the page sees it:
through the websocket of a server on a localhost port, from sending an edit to receiving
each image.

    python -m benchmarks.serve_latency            # 20 edits a row
    python -m benchmarks.serve_latency --edits 5

Rows (each scene at 640x360):

- ``figure5``: examples/figure5 (40 wide stylised beams, the interactive ``gain``);
- ``spot 2e4``: examples/spot_fog (20 000 beams) with the physical shader plus an
  interactive ``gain`` (``ft = gain * ft``).

Columns: an ``interactive`` slider edit to its first image (the session's plan: the full
image, an estimate from every n-th beam or a preview at 1/n size, whichever meets its 50 ms
budget; which one is printed) and to the full image (no rebuild); a baked (not interactive) parameter edit to the full image (a new kernel: the
OpenCL build included); a source edit to its diagnostics (``compiled``, the front end
only) and to the full image (front end, code generation and a PoCL build: each edit
changes a constant, so no cache hides the build).  Medians of ``--edits`` edits, each
waited for to the end (so none is dropped as stale), in milliseconds, wall clock.
"""
from __future__ import annotations

import argparse
import asyncio
import json
import shutil
import statistics
import struct
import tempfile
import time
from pathlib import Path
from typing import Any

from aiohttp.test_utils import TestClient, TestServer

from beamsl.io.serve import Session, create_app

ROOT = Path(__file__).resolve().parent.parent
SPOT_SHADER = """shader spot_gain(float gain = 1 [[ float min = 0, float max = 4, interactive ]],
                   float shade = 1 [[ float min = 0, float max = 2 ]])
{
    ft = gain * shade * ft * (1 + 1e-9 * 0);
}
"""


def _scenes(tmp: Path) -> list[tuple[str, Path, str, str, str]]:
    """(label, scene file, interactive param, baked param, a constant ending ``N)`` that
    source edits change)."""
    fig = tmp / "figure5"
    shutil.copytree(ROOT / "examples" / "figure5", fig)
    spot = tmp / "spot"
    shutil.copytree(ROOT / "examples" / "spot_fog", spot)
    (spot / "gain.bsl").write_text(SPOT_SHADER)
    data = json.loads((spot / "scene.json").read_text())
    data["shader"] = "gain.bsl"
    (spot / "scene.json").write_text(json.dumps(data))
    return [("figure5", fig / "scene.json", "gain", "rings", "hash(beamID) * 10)"),
            ("spot 2e4", spot / "scene.json", "gain", "shade", "1e-9 * 0)")]


async def _until(ws: Any, want: str) -> float:
    """Receive until a message of kind ``want`` (a JSON type, or an image level)."""
    while True:
        msg = await ws.receive(timeout=120)
        if isinstance(msg.data, bytes):
            n = struct.unpack(">I", msg.data[:4])[0]
            if json.loads(msg.data[4:4 + n])["level"] == want:
                return time.perf_counter()
        else:
            data = json.loads(msg.data)
            if data["type"] == "error":
                raise RuntimeError(data["message"])
            if data["type"] == want:
                return time.perf_counter()


async def _first_image(ws: Any) -> tuple[float, dict[str, Any]]:
    """Receive until an image; its arrival time and header."""
    while True:
        msg = await ws.receive(timeout=120)
        if isinstance(msg.data, bytes):
            n = struct.unpack(">I", msg.data[:4])[0]
            return time.perf_counter(), json.loads(msg.data[4:4 + n])
        data = json.loads(msg.data)
        if data["type"] == "error":
            raise RuntimeError(data["message"])


async def _row(scene: Path, live: str, baked: str, anchor: str, edits: int,
               stamp: int) -> tuple[dict[str, float], str]:
    session = Session(scene)
    cols: dict[str, list[float]] = {"first": [], "full": [], "baked": [], "compiled": [],
                                    "source": []}
    first = ""
    async with TestClient(TestServer(create_app(session), host="127.0.0.1", port=0)) as c:
        ws = await c.ws_connect("/ws")
        await ws.send_json({"type": "render"})
        await _until(ws, "full")  # warm: the kernel is built
        for i in range(edits):
            t0 = time.perf_counter()
            await ws.send_json({"type": "params", "values": {live: 1.0 + 0.1 * (i % 7)}})
            t1, head = await _first_image(ws)
            cols["first"].append(t1 - t0)
            plan = session.plan(session.snapshot())
            first = (f"{head['level']} 1/{plan[0][1]}" if head["level"] != "full" else "full")
            if head["level"] != "full":
                t1 = await _until(ws, "full")
            cols["full"].append(t1 - t0)
        for i in range(edits):
            t0 = time.perf_counter()
            await ws.send_json({"type": "params",
                                "values": {baked: 1.0 + 0.001 * (stamp + i)}})
            cols["baked"].append(await _until(ws, "full") - t0)
        source = session.source
        for i in range(edits):
            # a constant changed: new OpenCL each time, whatever PoCL cached before
            text = source.replace(anchor, anchor[:-2] + f"{anchor[-2]}.{stamp}{i})")
            assert text != source
            t0 = time.perf_counter()
            await ws.send_json({"type": "source", "text": text})
            cols["compiled"].append(await _until(ws, "compiled") - t0)
            cols["source"].append(await _until(ws, "full") - t0)
        await ws.close()
    return {k: statistics.median(v) * 1e3 for k, v in cols.items()}, first


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--edits", type=int, default=20, help="edits per column (median)")
    args = ap.parse_args()
    stamp = int(time.time()) % 100000
    with tempfile.TemporaryDirectory() as tmp:
        rows = [(label, asyncio.run(_row(scene, live, baked, anchor, args.edits, stamp)))
                for label, scene, live, baked, anchor in _scenes(Path(tmp))]
    head = ("scene", "slider->first image", "slider->full", "baked param->full",
            "source->diagnostics", "source->full")
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    for label, (r, first) in rows:
        print(f"| {label} | {r['first']:.0f} ms ({first}) | " + " | ".join(
            f"{r[k]:.0f} ms" for k in ("full", "baked", "compiled", "source")) + " |")


if __name__ == "__main__":
    main()
