"""``beamslc serve``: the live preview page (docs/serve.md).

``Session`` is an editing session on one scene file: the loaded scene, its last good
shader, the parameter values and the editor's text.

Only what an edit changes is rebuilt.  A parameter edit replaces the scene's parameter
values and nothing else: the shader object (and the kernel sources it caches) and the
beams stay, so an ``interactive`` parameter, a kernel argument, renders with the OpenCL
program already built.  A source edit compiles the text; while it has errors the last
good shader keeps rendering and the text is kept as typed.  ``save`` writes the source
and the parameter values (the scene file's ``params``, the rest of that file byte for
byte as it was) atomically, and only when the source compiles.

``create_app`` / ``run_server`` serve it with aiohttp: the page's assets (plain
HTML/JS/CSS in ``beamsl/data/serve``), the session's state, the scene's own files and one
websocket per page that carries edits in and images out.

Safety: it binds to 127.0.0.1 unless told otherwise; requests whose Host names another
machine (DNS rebinding) and websockets or POSTs from another origin (any web page the
user visits could try) are refused; the only files served are the page's own assets and
the scene's own files (the scene, its shader, includes and textures, under the scene's
folder with symbolic links resolved).  Every failure reaches the page as one short line
(a BeamslError's ``where: error: message``, or "internal error" with the detail logged).

Websocket protocol (text frames are JSON):
  page -> server  ``{"type": "params", "values": {NAME: VALUE}}``, ``{"type": "source",
                  "text": ...}``, ``{"type": "save"}``, ``{"type": "render"}``
  server -> page  ``compiled`` (diagnostics, parameter list), ``params`` (accepted),
                  ``saved``, ``error``; images as binary frames: a 4-byte big-endian
                  length, that many bytes of JSON header (``seq``, ``level``, size,
                  ``render_ms``, ``compiles``, ``builds``), then the PNG.
"""
from __future__ import annotations

import asyncio
import dataclasses
import hashlib
import ipaddress
import json
import logging
import re
import struct
import sys
import threading
import time
import webbrowser
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path, PurePosixPath
from typing import Any, Awaitable, Callable, Mapping
from urllib.parse import urlsplit

import numpy as np
from aiohttp import WSMsgType, web

from ..base.atomic import atomic_write_text
from ..base.diagnostics import BeamslError, CompileError, Diagnostic, RenderCancelled, \
    SourceCache, format_diagnostic
from ..base.images import png_bytes
from ..base.inputs import MAX_SCENE_BYTES, MAX_SOURCE_BYTES, read_limited
from ..compiler.shader import Shader, compile as bsl_compile
from ..lang.types import Type
from ..renderer.bind import kernel_source, resolve_params
from ..renderer.render import estimate_image, progressive_parts
from .scene import Scene, load_scene, parse_scene_text

PREVIEW_DIVISOR = 4  # the first image of an edit before a full one is timed: 1/4 size
PREVIEW_DIVISORS = (2, 4, 8)
# an edit's first image within this: the last full image's time says which plan meets it
PREVIEW_BUDGET_S = 0.05
PROGRESSIVE_MIN_BEAMS = 1000  # fewer, and an estimate from a part of them looks wrong
MAX_PARTS = 16
BUDGET_MARGIN = 0.75  # a smaller image's time is not quite its share (launches, PNG)
# "preview": the image at 1/n size; "estimate": every n-th beam at full size, the "full"
# image that follows adding the rest (beamsl.renderer.render.render_progressive)
LEVELS = ("preview", "estimate", "full")


def estimate_parts(full_s: float, budget_s: float) -> int:
    """Every how many beams an edit's estimate takes for it to come within ``budget_s``,
    the full image taking ``full_s`` (2 to MAX_PARTS)."""
    need = full_s / max(budget_s * BUDGET_MARGIN, 1e-9)
    return int(min(MAX_PARTS, max(2, np.ceil(need))))


@dataclass(frozen=True)
class Frame:
    """One rendered image for the page: PNG bytes (sRGB, 8-bit) and what it took."""

    png: bytes
    width: int
    height: int
    level: str
    render_s: float
    built: bool  # this render needed a kernel the session had not built before


@dataclass(frozen=True)
class Compiled:
    """The outcome of compiling the editor's text: a shader, or None and the errors."""

    text: str
    shader: Shader | None
    diagnostics: list[dict[str, Any]]
    message: str | None = None  # an error outside the source (a generator, say)


class Session:
    """The live page's state for the scene file at ``path`` (``size``: render at this
    (width, height) instead of the camera's).  Mutated from one thread (the server's event
    loop); ``render`` may run in another on a ``snapshot``."""

    def __init__(self, path: str | Path, size: tuple[int, int] | None = None,
                 preview_budget_s: float | None = PREVIEW_BUDGET_S) -> None:
        self.path = Path(path).absolute()
        self.size = size
        # None: every edit sends the 1/PREVIEW_DIVISOR preview, then the full image
        self.preview_budget_s = preview_budget_s
        self.full_s: float | None = None  # the last full image's render time
        self.encode_s = 0.0                # and its PNG's
        # the last estimate's split of the beams: (beams, n, every n-th, the rest)
        self._split: tuple[Any, int, Any, Any] | None = None
        # the last estimate: its scene, image (of its beams alone), the other beams and
        # its render time, for the full image that follows it
        self._part: tuple[Scene, np.ndarray, Any, float] | None = None
        text = self._scene_text()
        data = parse_scene_text(text, str(self.path))
        self.scene: Scene = load_scene(self.path, {"size": size} if size else None)
        self.shader_path = Path(self.scene.shader.program.main_file).absolute()
        base = self.path.parent
        inc = data.get("include", [])
        self._include = [base / str(i) for i in (inc if isinstance(inc, list) else [inc])]
        self._defines = {str(k): str(v) for k, v in dict(data.get("defines", {})).items()}
        self.params: dict[str, Any] = dict(data.get("params", {}))
        self.source = read_limited(self.shader_path, MAX_SOURCE_BYTES, "shader").decode(
            "utf-8-sig", errors="replace")
        self.source_ok = True
        self.diagnostics = self._diagnostics(self.scene.shader.diagnostics,
                                             self.scene.shader.sources)
        self.message: str | None = None
        self.compiles = 1  # the front end's runs: the load, then one per source edit
        self.builds = 0    # distinct render kernels the renders needed
        self._kernels: set[str] = set()
        self._lock = threading.Lock()

    # -- what the page shows ------------------------------------------------------------

    @property
    def shader(self) -> Shader:
        return self.scene.shader

    @property
    def shader_name(self) -> str:
        """The shader file as the page shows it: relative to the scene's folder."""
        try:
            return str(self.shader_path.relative_to(self.path.parent))
        except ValueError:
            return str(self.shader_path)

    def state(self) -> dict[str, Any]:
        cam = self.scene.camera
        return {"scene": self.path.name, "shader_file": self.shader_name,
                "shader": self.shader.name, "source": self.source,
                "source_ok": self.source_ok, "diagnostics": self.diagnostics,
                "message": self.message, "params": self.param_list(),
                "size": [cam.width, cam.height], "compiles": self.compiles,
                "builds": self.builds}

    def param_list(self) -> list[dict[str, Any]]:
        """Each parameter (attributes aside) with its current value and its widget."""
        values = resolve_params(self.shader, self.params)
        return [param_widget(p.name, p.type, values[p.name], p.metadata, p.interactive,
                             p.line) for p in self.shader.params
                if not p.attribute and p.name in values]

    # -- edits --------------------------------------------------------------------------

    def set_params(self, values: Mapping[str, Any]) -> bool:
        """Take new values for some parameters (refused whole, with the parameter's name,
        when one is not valid); True when one of them is baked into the kernel (not
        ``interactive``), so the next render builds another."""
        if not isinstance(values, Mapping):
            raise BeamslError("params: needs an object of NAME: VALUE")
        merged = {**self.params, **values}
        resolve_params(self.shader, merged)
        changed = [k for k, v in values.items() if self.params.get(k, _MISSING) != v]
        self.params = merged
        self.scene = dataclasses.replace(self.scene, params=dict(merged))
        baked = {p.name for p in self.shader.params if not p.interactive}
        return any(k in baked for k in changed)

    def compile_text(self, text: str) -> Compiled:
        """Compile ``text`` as the scene's shader (no state changes: may run in a worker)."""
        if not isinstance(text, str):
            return Compiled("", None, [], "source: needs text")
        if len(text.encode("utf-8", "replace")) > MAX_SOURCE_BYTES:
            return Compiled(text, None, [], f"source: longer than {MAX_SOURCE_BYTES} bytes")
        try:
            # one line ending in .bsl would be taken for a path
            shader = bsl_compile(text if "\n" in text else text + "\n",
                                 filename=str(self.shader_path),
                                 include=[self.shader_path.parent, *self._include],
                                 defines=self._defines)
        except CompileError as exc:
            return Compiled(text, None, self._diagnostics(exc.diagnostics, exc.sources))
        except BeamslError as exc:
            return Compiled(text, None, [], _one_line(exc))
        if shader.result.kind.runner != "render":
            return Compiled(text, None, self._diagnostics(shader.diagnostics,
                                                          shader.sources),
                            f"'{shader.name}' is a {shader.decl.kind}, which makes beams; "
                            "the scene's shader renders them ('shader NAME(...) { ... }')")
        return Compiled(text, shader, self._diagnostics(shader.diagnostics, shader.sources))

    def apply(self, compiled: Compiled) -> list[str]:
        """Take a compile's outcome: the text always, the shader when it has one.  Values
        the new shader cannot take are dropped; returns a note for each."""
        self.compiles += 1
        self.source = compiled.text
        self.diagnostics, self.message = compiled.diagnostics, compiled.message
        self.source_ok = compiled.shader is not None
        if compiled.shader is None:
            return []
        shader, kept, notes = compiled.shader, {}, []
        for name, value in self.params.items():
            try:
                resolve_params(shader, {**kept, name: value})
                kept[name] = value
            except BeamslError as exc:
                notes.append(f"{exc.message}: its value {json.dumps(value)} is dropped")
        self.params = kept
        self.scene = dataclasses.replace(self.scene, shader=shader, params=dict(kept))
        return notes

    # -- rendering ----------------------------------------------------------------------

    def snapshot(self) -> Scene:
        """The scene as it is now, for a render in another thread (edits replace
        ``self.scene``, never change it)."""
        return self.scene

    def plan(self, scene: Scene) -> list[tuple[str, int]]:
        """The images an edit of ``scene`` sends, in order: (level, n).  The first must
        come within ``preview_budget_s``, predicted from the last full image's time: the
        full image alone when it fits; else, with enough beams and no surfaces (whose
        light is not split by beams), an estimate from every n-th beam, n chosen so that
        it fits; else a preview at 1/n size that fits.  Before a full image is timed (or
        with no budget): the 1/PREVIEW_DIVISOR preview."""
        budget, full_s, png_s = self.preview_budget_s, self.full_s, self.encode_s
        if budget is None or full_s is None:
            return [("preview", PREVIEW_DIVISOR), ("full", 1)]
        if full_s + png_s <= budget:
            return [("full", 1)]
        if len(scene.beams) >= PROGRESSIVE_MIN_BEAMS and scene.occluders is None:
            # the estimate is full size: its PNG takes what the full image's did
            parts = estimate_parts(full_s, max(budget - png_s, budget / 4))
            return [("estimate", parts), ("full", 1)]
        need = (full_s + png_s) / max(budget * BUDGET_MARGIN, 1e-9)
        div = next((d for d in PREVIEW_DIVISORS if d * d >= need), PREVIEW_DIVISORS[-1])
        return [("preview", div), ("full", 1)]

    def render(self, scene: Scene, level: str, cancel: threading.Event | None = None,
               n: int = PREVIEW_DIVISOR) -> Frame:
        """Render ``scene`` at ``level``: ``preview`` at 1/n size, ``estimate`` from every
        n-th beam (the ``full`` render of the same scene after it adds the rest), or
        ``full``; once ``cancel`` is set the render stops with RenderCancelled."""
        if level not in LEVELS:
            raise BeamslError(f"unknown level {level!r} ({', '.join(LEVELS)})")
        cam = scene.camera
        if level == "preview":
            cam = cam.with_size(max(1, cam.width // n), max(1, cam.height // n))
            scene = dataclasses.replace(scene, camera=cam)
        t0 = time.perf_counter()
        ks = kernel_source(scene.shader, resolve_params(scene.shader, scene.params),
                           scene.medium, scene.options)
        key = hashlib.sha256(ks.source.encode()).hexdigest()
        with self._lock:
            built = key not in self._kernels
            if built:
                self._kernels.add(key)
                self.builds += 1
            part, self._part = self._part, None
        if level == "estimate":
            if scene.occluders is not None:  # their surfaces' light is not split by beams
                raise BeamslError("an estimate from part of the beams needs a scene "
                                  "without occluders")
            with self._lock:
                split = self._split
            if split is None or split[0] is not scene.beams or split[1] != n:
                split = (scene.beams, n, *progressive_parts(scene.beams, n))
                with self._lock:
                    self._split = split
            first, rest = split[2], split[3]
            got = dataclasses.replace(scene, beams=first).render(cancel=cancel).image
            image = estimate_image(got, len(scene.beams), len(first))
            with self._lock:
                self._part = (scene, got, rest, time.perf_counter() - t0)
        elif level == "full" and part is not None and part[0] is scene:
            # the estimate's beams are rendered: add the rest's
            image = part[1] + dataclasses.replace(scene, beams=part[2]).render(
                cancel=cancel).image
        else:
            image = scene.render(cancel=cancel).image
        render_s = time.perf_counter() - t0
        t_png = time.perf_counter()
        png = encode_png(image)
        if level == "full":
            self.full_s = render_s + (part[3] if part is not None and part[0] is scene else 0.0)
            self.encode_s = time.perf_counter() - t_png
        return Frame(png, cam.width, cam.height, level, render_s, built)

    # -- saving -------------------------------------------------------------------------

    def save(self) -> list[str]:
        """Write the source to the shader file and the values to the scene file's
        ``params``, each atomically; refused while the source has errors."""
        if not self.source_ok:
            raise BeamslError("not saved: the shader has errors (fix them first; the "
                              "page keeps your text)", str(self.shader_path))
        resolve_params(self.shader, self.params)
        text = self._scene_text()
        new = with_params(text, self.params, str(self.path))
        written = []
        try:
            on_disk: bytes | None = self.shader_path.read_bytes()
        except OSError:
            on_disk = None
        if on_disk != self.source.encode("utf-8"):
            atomic_write_text(self.shader_path, self.source)
            written.append(str(self.shader_path))
        if new != text:
            atomic_write_text(self.path, new)
            written.append(str(self.path))
        return written

    def files(self) -> set[Path]:
        """The scene's own files (resolved): the scene, its shader and the includes and
        textures it names."""
        out = {self.path, self.shader_path, *map(Path, self.shader.program.files)}
        for entry in self.scene.textures.values():
            out.add(Path(entry["file"] if isinstance(entry, Mapping) else entry))
        return {p.resolve() for p in out}

    def _diagnostics(self, diags: list[Diagnostic], sources: SourceCache | None
                     ) -> list[dict[str, Any]]:
        names = {str(self.shader_path): self.shader_name,
                 str(self.scene.shader.program.main_file): self.shader_name}
        return _diagnostics(diags, sources, names)

    def _scene_text(self) -> str:
        raw = read_limited(self.path, MAX_SCENE_BYTES, "scene file")
        try:
            return raw.decode("utf-8")
        except UnicodeDecodeError as exc:
            raise BeamslError(f"the scene file is not UTF-8 text (byte {exc.start} is not)",
                              str(self.path)) from None


_MISSING = object()


def param_widget(name: str, type_name: str, value: Any, metadata: Mapping[str, Any],
                 interactive: bool, line: int) -> dict[str, Any]:
    """How the page edits one parameter: ``slider`` (float, int), ``checkbox`` (bool, or
    an int with min 0 and max 1, or ``string widget = "checkBox"``), ``color`` (a picker),
    ``vector`` (three numbers) or ``text``; min/max/step from the metadata, else a range
    round the value."""
    t = Type(type_name) if type_name in {x.value for x in Type} else Type.VECTOR
    v = _plain(value)
    if isinstance(v, list) and not t.is_triple:  # folded defaults are arrays
        v = v[0] if v else 0.0
    if isinstance(v, list) and len(v) == 1:
        v = v * 3
    meta = {k: _plain(x) for k, x in metadata.items()}
    out: dict[str, Any] = {"name": name, "type": type_name, "value": v,
                           "interactive": interactive, "line": line,
                           "help": str(meta.get("help", "")),
                           "label": str(meta.get("label", name))}
    widget = str(meta.get("widget", "")).lower()
    if t == Type.BOOL or widget in ("checkbox", "boolean") or (
            t == Type.INT and meta.get("min") == 0 and meta.get("max") == 1):
        return {**out, "widget": "checkbox"}
    if t == Type.STRING:
        return {**out, "widget": "text"}
    if t == Type.COLOR:
        return {**out, "widget": "color"}
    if t.is_triple:
        return {**out, "widget": "vector"}
    x = float(v)
    lo = _number(meta.get("min"))
    hi = _number(meta.get("max"))
    if lo is None:
        lo = 0.0 if x >= 0 else 2 * x
    if hi is None:
        hi = max(2 * x if x > 0 else 1.0, lo + 1.0)
    if hi <= lo:
        hi = lo + 1.0
    step = _number(meta.get("step"))
    if step is None or step <= 0:
        step = 1.0 if t == Type.INT else _round_step((hi - lo) / 200)
    if t == Type.INT:
        lo, hi, step = float(np.floor(lo)), float(np.ceil(hi)), max(1.0, float(round(step)))
    return {**out, "widget": "slider", "min": lo, "max": hi, "step": step}


def _number(x: Any) -> float | None:
    if isinstance(x, bool) or not isinstance(x, (int, float)) or not np.isfinite(x):
        return None
    return float(x)


def _round_step(s: float) -> float:
    """``s`` rounded down to 1, 2 or 5 times a power of ten (a step people can read)."""
    if s <= 0 or not np.isfinite(s):
        return 0.01
    e = 10.0 ** np.floor(np.log10(s))
    return float(max(m for m in (1, 2, 5) if m * e <= s * (1 + 1e-9)) * e)


def _plain(v: Any) -> Any:
    """A parameter value or metadata as JSON data."""
    if isinstance(v, (np.bool_, bool)):
        return bool(v)
    if isinstance(v, np.ndarray):
        return [_plain(x) for x in v.reshape(-1)]
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    if isinstance(v, Mapping):
        return {str(k): _plain(x) for k, x in v.items()}
    if isinstance(v, (np.integer, int)):
        return int(v)
    if isinstance(v, (np.floating, float)):
        return float(v)
    return v if isinstance(v, str) or v is None else str(v)


def _one_line(exc: BeamslError) -> str:
    return f"{exc.where}: error: {exc.message}" if exc.where else f"error: {exc.message}"


def _diagnostics(diags: list[Diagnostic], sources: SourceCache | None,
                 names: Mapping[str, str]) -> list[dict[str, Any]]:
    """Diagnostics for the page: position, severity, message and the gcc-style text, with
    the file names in ``names`` shown as their values (the shader as the scene names it,
    not its absolute path)."""
    out = []
    for d in diags:
        s = d.span
        text = format_diagnostic(d, sources)
        for full, shown in names.items():
            text = re.sub(rf"(?m)^{re.escape(full)}(?=:)", lambda _: shown, text)
        out.append({"severity": d.severity, "code": d.code, "message": d.message,
                    "file": names.get(s.file, s.file) if s is not None else None,
                    "line": s.line if s is not None else 0,
                    "col": s.col if s is not None else 0,
                    "end_line": s.end_line if s is not None else 0,
                    "end_col": s.end_col if s is not None else 0,
                    "text": text})
    return out


def encode_png(rgb: np.ndarray) -> bytes:
    """Linear (H, W, 3) radiance as an 8-bit sRGB PNG, as ``beamslc render -o x.png``
    writes it."""
    return png_bytes(rgb, "preview")


_WS = re.compile(r"[ \t\n\r]*")


def with_params(text: str, params: Mapping[str, Any], where: str) -> str:
    """Scene file ``text`` with its top-level ``params`` replaced by ``params`` (added
    after ``shader`` when absent and ``params`` is not empty); every other byte is kept."""
    bom = "\ufeff" if text.startswith("\ufeff") else ""
    body = text[len(bom):]
    spans = _top_level(body, where)
    value = json.dumps(_plain(dict(params)), allow_nan=False)
    if "params" in spans:
        _, start, end = spans["params"]
        out = body[:start] + value + body[end:]
    elif not params:
        return text
    elif "shader" not in spans:
        raise BeamslError("the scene file has no 'shader' key any more; not saved", where)
    else:
        key_start, _, end = spans["shader"]
        line_start = body.rfind("\n", 0, key_start) + 1
        indent = body[line_start:key_start]
        sep = f",\n{indent}" if line_start and not indent.strip() else ", "
        out = body[:end] + f'{sep}"params": {value}' + body[end:]
    before, after = parse_scene_text(body, where), parse_scene_text(out, where)
    before.pop("params", None)
    got = after.pop("params", {})
    if before != after or got != json.loads(value):
        raise BeamslError("cannot rewrite the scene file's params in place", where)
    return bom + out


def _top_level(text: str, where: str) -> dict[str, tuple[int, int, int]]:
    """For each key of the top-level object: where the key starts, and its value's span."""
    dec = json.JSONDecoder()
    i = _WS.match(text, 0).end()  # type: ignore[union-attr]
    if text[i:i + 1] != "{":
        raise BeamslError("a scene file holds one JSON object", where)
    i = _WS.match(text, i + 1).end()  # type: ignore[union-attr]
    spans: dict[str, tuple[int, int, int]] = {}
    if text[i:i + 1] == "}":
        return spans
    try:
        while True:
            key, j = dec.raw_decode(text, i)
            j = _WS.match(text, j).end()  # type: ignore[union-attr]
            if text[j] != ":":
                raise ValueError
            j = _WS.match(text, j + 1).end()  # type: ignore[union-attr]
            _, end = dec.raw_decode(text, j)
            spans[key] = (i, j, end)
            i = _WS.match(text, end).end()  # type: ignore[union-attr]
            if text[i] == "}":
                return spans
            if text[i] != ",":
                raise ValueError
            i = _WS.match(text, i + 1).end()  # type: ignore[union-attr]
    except (ValueError, IndexError):
        raise BeamslError("the scene file is not valid JSON any more; not saved",
                          where) from None


# -- the server --------------------------------------------------------------------------

log = logging.getLogger("beamsl.serve")
ASSETS_DIR = Path(__file__).resolve().parent.parent / "data" / "serve"
_TYPES = {".html": "text/html", ".js": "text/javascript", ".css": "text/css",
          ".svg": "image/svg+xml", ".png": "image/png"}
_LOCAL_NAMES = {"localhost", "127.0.0.1", "::1"}
_CSP = ("default-src 'none'; script-src 'self'; style-src 'self'; img-src 'self' blob:; "
        "connect-src 'self'; base-uri 'none'; form-action 'none'; frame-ancestors 'none'")
SESSION = web.AppKey("session", Session)
EXECUTOR = web.AppKey("executor", ThreadPoolExecutor)
HOSTS = web.AppKey("hosts", object)


def create_app(session: Session, host: str = "127.0.0.1") -> web.Application:
    """The page's application for ``session``, served on ``host`` (which names the Host
    headers it accepts: loopback names for a loopback address, any for 0.0.0.0 / ::)."""
    app = web.Application(middlewares=[_guard], client_max_size=2 * MAX_SOURCE_BYTES)
    app[SESSION] = session
    # one worker: renders and compiles run in order, off the event loop, on one OpenCL queue
    app[EXECUTOR] = ThreadPoolExecutor(1, thread_name_prefix="beamsl-render")
    app[HOSTS] = _accepted_hosts(host)
    app.router.add_get("/", _index)
    app.router.add_get("/assets/{name}", _asset)
    app.router.add_get("/api/state", _state)
    app.router.add_get("/files/{tail:.*}", _file)
    app.router.add_get("/ws", _websocket)

    async def stop(app: web.Application) -> None:
        app[EXECUTOR].shutdown(wait=False, cancel_futures=True)
    app.on_cleanup.append(stop)
    return app


def _accepted_hosts(host: str) -> set[str] | None:
    """Host names a request may give; None: any (the server listens on every address)."""
    try:
        addr = ipaddress.ip_address(host.strip("[]"))
    except ValueError:
        return {host.lower()} | (_LOCAL_NAMES if host.lower() == "localhost" else set())
    if addr.is_unspecified:
        return None
    return {str(addr)} | (_LOCAL_NAMES if addr.is_loopback else set())


def _host_name(value: str) -> str:
    return (urlsplit("//" + value).hostname or "").lower()


@web.middleware
async def _guard(request: web.Request,
                 handler: Callable[[web.Request], Awaitable[web.StreamResponse]]
                 ) -> web.StreamResponse:
    hosts = request.app[HOSTS]
    host = request.headers.get("Host", "")
    if hosts is not None and _host_name(host) not in hosts:  # type: ignore[operator]
        return web.Response(status=403, text="refused: unknown Host\n")
    origin = request.headers.get("Origin")
    if origin is not None and (request.method != "GET" or request.path == "/ws"):
        parts = urlsplit(origin)
        if parts.scheme not in ("http", "https") or parts.netloc.lower() != host.lower():
            return web.Response(status=403, text="refused: cross-origin request\n")
    try:
        response = await handler(request)
    except web.HTTPException:
        raise
    except BeamslError as exc:
        return web.json_response({"error": _one_line(exc)}, status=400)
    except Exception:
        log.exception("beamslc serve: %s %s failed", request.method, request.path)
        return web.json_response({"error": "internal error (see the server's log)"},
                                 status=500)
    if not isinstance(response, web.WebSocketResponse):
        response.headers.setdefault("Content-Security-Policy", _CSP)
        response.headers.setdefault("X-Content-Type-Options", "nosniff")
        response.headers.setdefault("Referrer-Policy", "no-referrer")
        response.headers.setdefault("Cache-Control", "no-store")
    return response


async def _index(request: web.Request) -> web.StreamResponse:
    return web.FileResponse(ASSETS_DIR / "index.html", headers={"Content-Type": "text/html"})


async def _asset(request: web.Request) -> web.StreamResponse:
    name = request.match_info["name"]
    served = {p.name: p for p in ASSETS_DIR.iterdir() if p.is_file() and p.suffix in _TYPES}
    if name not in served:
        raise web.HTTPNotFound()
    return web.FileResponse(served[name], headers={"Content-Type": _TYPES[served[name].suffix]})


async def _state(request: web.Request) -> web.StreamResponse:
    return web.json_response(request.app[SESSION].state())


async def _file(request: web.Request) -> web.StreamResponse:
    """``/files/REL``: one of the scene's own files, REL relative to the scene's folder."""
    session = request.app[SESSION]
    rel = request.match_info["tail"]
    parts = PurePosixPath(rel).parts
    if (not rel or rel.startswith("/") or "\\" in rel or "\x00" in rel or ".." in parts
            or ":" in rel):
        raise web.HTTPForbidden(text="refused: outside the scene's files\n")
    folder = session.path.parent.resolve()
    try:
        target = (folder / rel).resolve()
    except (OSError, RuntimeError):
        raise web.HTTPForbidden(text="refused: outside the scene's files\n") from None
    if not target.is_relative_to(folder):
        raise web.HTTPForbidden(text="refused: outside the scene's files\n")
    if target not in session.files() or not target.is_file():
        raise web.HTTPNotFound(text="not one of the scene's files\n")
    kind = {".json": "application/json", ".bsl": "text/plain"}.get(target.suffix,
                                                                   "application/octet-stream")
    return web.FileResponse(target, headers={"Content-Type": f"{kind}; charset=utf-8"
                                             if kind.startswith(("text", "application/j"))
                                             else kind})


class _Page:
    """One websocket: its edits go to the session; its render loop sends images, the
    preview then the full size; a newer edit cancels the render under way (between its
    kernel launches) and drops its result, and the full size of a stale edit never
    starts."""

    def __init__(self, app: web.Application, ws: web.WebSocketResponse) -> None:
        self.session, self.executor, self.ws = app[SESSION], app[EXECUTOR], ws
        self.seq = 0  # the latest edit; a render for an older one is stale
        self.wake = asyncio.Event()
        self.cancel: threading.Event | None = None  # the render under way's
        self.cancelled = 0  # renders stopped by a newer edit

    def edited(self) -> None:
        self.seq += 1
        self.wake.set()
        if self.cancel is not None:
            self.cancel.set()  # the render under way is stale: stop it at its next slice

    async def send(self, kind: str, **data: Any) -> None:
        if not self.ws.closed:
            await self.ws.send_str(json.dumps({"type": kind, **data}))

    async def render_loop(self) -> None:
        loop = asyncio.get_running_loop()
        while True:
            await self.wake.wait()
            self.wake.clear()
            seq, scene = self.seq, self.session.snapshot()
            for level, n in self.session.plan(scene):
                if seq != self.seq:
                    break
                self.cancel = threading.Event()
                try:
                    frame = await loop.run_in_executor(self.executor, self.session.render,
                                                       scene, level, self.cancel, n)
                except RenderCancelled:
                    self.cancelled += 1
                    break
                except BeamslError as exc:
                    await self.send("error", message=_one_line(exc), seq=seq)
                    break
                except Exception:
                    log.exception("beamslc serve: render failed")
                    await self.send("error", message="internal error while rendering "
                                    "(see the server's log)", seq=seq)
                    break
                if seq != self.seq or self.ws.closed:
                    break  # stale: a newer edit is waiting
                header = json.dumps({"seq": seq, "level": level, "width": frame.width,
                                     "height": frame.height,
                                     "render_ms": round(frame.render_s * 1e3, 2),
                                     "built": frame.built,
                                     "compiles": self.session.compiles,
                                     "builds": self.session.builds}).encode()
                await self.ws.send_bytes(struct.pack(">I", len(header)) + header + frame.png)

    async def handle(self, text: str) -> None:
        try:
            msg = json.loads(text)
            if not isinstance(msg, dict):
                raise ValueError
        except ValueError:
            await self.send("error", message="error: a message is one JSON object")
            return
        kind = msg.get("type")
        try:
            if kind == "render":
                self.edited()
            elif kind == "params":
                recompiles = self.session.set_params(msg.get("values"))
                await self.send("params", recompiles=recompiles)
                self.edited()
            elif kind == "source" and msg.get("text") == self.session.source:
                s = self.session  # nothing changed (Save sends the text first)
                await self.send("compiled", ok=s.source_ok, diagnostics=s.diagnostics,
                                message=s.message, notes=[], params=s.param_list(),
                                compiles=s.compiles)
            elif kind == "source":
                loop = asyncio.get_running_loop()
                compiled = await loop.run_in_executor(self.executor,
                                                      self.session.compile_text,
                                                      msg.get("text"))
                notes = self.session.apply(compiled)
                s = self.session
                await self.send("compiled", ok=s.source_ok, diagnostics=s.diagnostics,
                                message=s.message, notes=notes, params=s.param_list(),
                                compiles=s.compiles)
                if compiled.shader is not None:
                    self.edited()
            elif kind == "save":
                files = self.session.save()
                await self.send("saved", files=[Path(f).name for f in files])
            else:
                await self.send("error", message=f"error: unknown message type {kind!r}")
        except BeamslError as exc:
            await self.send("error", message=_one_line(exc), request=kind,
                            diagnostics=self.session.diagnostics if kind == "save" else [])
        except Exception:
            log.exception("beamslc serve: %s failed", kind)
            await self.send("error", message=f"internal error handling {kind!r} (see the "
                            "server's log)", request=kind)


async def _websocket(request: web.Request) -> web.StreamResponse:
    ws = web.WebSocketResponse(max_msg_size=2 * MAX_SOURCE_BYTES, heartbeat=30)
    await ws.prepare(request)
    page = _Page(request.app, ws)
    task = asyncio.create_task(page.render_loop())
    try:
        async for msg in ws:
            if msg.type == WSMsgType.TEXT:
                await page.handle(msg.data)
            elif msg.type == WSMsgType.ERROR:
                break
    finally:
        task.cancel()
    return ws


def run_server(session: Session, host: str = "127.0.0.1", port: int = 0,
               open_browser: bool = True) -> None:
    """Serve ``session`` until interrupted, printing the URL (``port`` 0: a free one)."""
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    logging.getLogger("aiohttp.access").setLevel(logging.WARNING)

    async def main() -> None:
        runner = web.AppRunner(create_app(session, host), handle_signals=False)
        await runner.setup()
        site = web.TCPSite(runner, host, port)
        try:
            await site.start()
        except OSError as exc:
            await runner.cleanup()
            raise BeamslError(f"cannot listen on {host}:{port}: {exc.strerror or exc}",
                              "--port") from None
        try:
            bound = runner.addresses[0][1]
            shown = f"[{host}]" if ":" in host else host
            url = f"http://{shown}:{bound}/"
            print(f"beamslc serve: {session.path.name} at {url} (Ctrl-C stops)", flush=True)
            if open_browser:
                webbrowser.open(url)
            while True:
                await asyncio.sleep(3600)
        finally:
            await runner.cleanup()

    t0 = time.perf_counter()
    try:
        asyncio.run(main())
    except KeyboardInterrupt:
        print(f"beamslc serve: stopped after {time.perf_counter() - t0:.0f} s",
              file=sys.stderr)
