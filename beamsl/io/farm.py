"""Frames and image tiles of a sequence as tasks on a Dask cluster (``beamslc render
--cluster``, docs/farm.md).

The client sends each task the scene file's path, the overrides, the frame and, for a tile,
its rectangle, never beams or images: a worker loads the frame's scene itself (so it
generates the beams from the scene and its seed), renders and, for a whole frame, writes
the image atomically (beamsl.io.sequence's writer and metadata).  A tile is rendered
through a crop of the frame's camera (Camera.crop), whose every per-pixel quantity is the
frame's, and sent back; the client assembles a frame's tiles, bit-identical to a render
of the whole frame in one process, and writes it atomically.

Workers are long-lived processes: each builds a shader's OpenCL program once (its own
program cache, beamsl.renderer.opencl) and shares PoCL's compiled-kernel cache folder with
the other workers on its machine (beamsl.renderer.pocl_cache).  A task that raises an
unexpected error is retried (``retries``), one whose worker dies is rescheduled by Dask;
an error in the scene (a BeamslError) is not retried but reported as ``frame N: message``.
"""
from __future__ import annotations

import logging
import math
import os
import re
import secrets
import sys
import time
from contextlib import contextmanager
from dataclasses import dataclass, field, replace
from typing import Any, Callable, Iterable, Iterator, Mapping

import numpy as np

from ..base.diagnostics import BeamslError, format_diagnostic
from ..base.inputs import UNCONFINED, FileAccess
from .sequence import (DEFAULT_FPS, FrameResult, _finite_fps, _paths, check_pattern,
                       format_frames, frame_is_complete, frame_list_and_text,
                       frame_metadata, image_metadata, load_frame, render_frame,
                       sequence_overrides, write_frame)

DEFAULT_WORKERS = 2
MAX_LOCAL_WORKERS = 256
DEFAULT_RETRIES = 2
CONNECT_TIMEOUT_S = 10.0
_POLL_S = 0.25
_CLUSTER_HELP = "local (2 workers), local:N (N worker processes) or tcp://HOST:PORT"


class FarmError(BeamslError):
    """Frames that failed on the farm: ``failures`` maps each to its message; the message
    is the first's (``frame N: ...``) and a count of the others."""

    def __init__(self, failures: Mapping[int, str], where: str | None = None):
        self.failures = dict(sorted(failures.items()))
        first, text = next(iter(self.failures.items()))
        more = len(self.failures) - 1
        message = text if not more else (
            f"{text} (and {more} more frame{'s' * (more > 1)} failed: "
            f"{format_frames(f for f in self.failures if f != first)})")
        super().__init__(message, where)

    def __reduce__(self) -> tuple:
        return (type(self), (self.failures, self.where))


# -- clusters -------------------------------------------------------------------------------

def parse_cluster(spec: str) -> tuple[str, int | str]:
    """``("local", N)`` for ``local`` / ``local:N``, ``("tcp", address)`` for
    ``tcp://HOST:PORT``; anything else is a BeamslError naming --cluster."""
    text = spec.strip() if isinstance(spec, str) else ""
    m = re.fullmatch(r"local(?::(\d{1,6}))?", text)
    if m:
        n = int(m[1]) if m[1] else DEFAULT_WORKERS
        if not 1 <= n <= MAX_LOCAL_WORKERS:
            raise BeamslError(f"--cluster {spec!r}: the number of local workers must be in "
                              f"1..{MAX_LOCAL_WORKERS}")
        return "local", n
    m = re.fullmatch(r"tcp://(\[[0-9A-Fa-f:]+\]|[A-Za-z0-9.-]+):(\d{1,5})", text)
    if m and 0 < int(m[2]) < 65536:
        return "tcp", text
    raise BeamslError(f"--cluster {spec!r}: not a cluster; give {_CLUSTER_HELP}")


@contextmanager
def open_client(spec: str, *, quiet_logs: bool = True) -> Iterator[Any]:
    """A dask.distributed Client for the --cluster text ``spec`` (parse_cluster): a
    LocalCluster of N single-threaded worker processes (PoCL spreads each render over the
    cores, so each worker gets its share of them), closed on exit, or a connection to the
    scheduler at tcp://HOST:PORT.  ``quiet_logs``: Dask's log lines (a worker's death, a
    task's traceback) stay off stderr."""
    kind, arg = parse_cluster(spec)
    from distributed import Client, LocalCluster
    level = logging.CRITICAL if quiet_logs else logging.WARNING
    if kind == "tcp":
        logging.getLogger("distributed").setLevel(level)
        try:
            client = Client(str(arg), timeout=CONNECT_TIMEOUT_S)
        except (OSError, TimeoutError) as exc:
            raise BeamslError(f"--cluster {spec}: cannot reach the scheduler "
                              f"({_short(exc)})") from None
        try:
            yield client
        finally:
            client.close()
        return
    n = int(arg)
    env = {}
    if "POCL_CPU_MAX_CU_NUM" not in os.environ:
        env["POCL_CPU_MAX_CU_NUM"] = str(max(1, (os.cpu_count() or 1) // n))
    cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                           dashboard_address=None, silence_logs=level, env=env)
    try:
        client = Client(cluster)
        try:
            yield client
        finally:
            client.close()
    finally:
        cluster.close()


def _short(exc: BaseException) -> str:
    text = " ".join(str(exc).split()) or type(exc).__name__
    return text if len(text) <= 300 else text[:297] + "..."


# -- tiles ----------------------------------------------------------------------------------

def parse_tiles(text: str | int) -> tuple[int, int] | int:
    """``N`` (an int: N tiles, the grid chosen nearest to square tiles) or ``(cols, rows)``
    from ``CxR``; a BeamslError naming --tiles otherwise."""
    if isinstance(text, (int, np.integer)) and not isinstance(text, bool):
        n = int(text)
        if not 1 <= n <= 65536:
            raise BeamslError(f"--tiles {n}: needs 1..65536 tiles")
        return n
    s = str(text).strip().lower()
    m = re.fullmatch(r"(\d{1,5})(?:x(\d{1,5}))?", s)
    if not m or int(m[1]) < 1 or (m[2] is not None and int(m[2]) < 1):
        raise BeamslError(f"--tiles {text!r}: needs N (a number of tiles, e.g. 4) or "
                          f"COLSxROWS (e.g. 4x2), whole numbers >= 1")
    return int(m[1]) if m[2] is None else (int(m[1]), int(m[2]))


def tile_rects(width: int, height: int, tiles: tuple[int, int] | int,
               align: int) -> list[tuple[int, int, int, int]]:
    """The ``(x, y, w, h)`` image tiles of a ``width`` x ``height`` frame, row by row:
    ``tiles`` is N (the cols x rows = N grid whose tiles are nearest to square) or
    ``(cols, rows)``.  Edges fall on the renderer's ``align``-pixel tile grid (a tile is
    then rendered as its frame's render tiles are), so a frame of fewer render tiles than
    asked gets fewer, larger tiles."""
    if isinstance(tiles, tuple):
        cols, rows = tiles
    else:
        pairs = [(c, tiles // c) for c in range(1, tiles + 1) if tiles % c == 0]
        cols, rows = min(pairs, key=lambda p: abs(math.log((width / p[0]) / (height / p[1]))))
    nx, ny = -(-width // align), -(-height // align)
    cols, rows = min(cols, nx), min(rows, ny)
    xs = [min(width, ((i * nx + cols // 2) // cols) * align) for i in range(cols + 1)]
    ys = [min(height, ((j * ny + rows // 2) // rows) * align) for j in range(rows + 1)]
    xs[-1], ys[-1] = width, height
    return [(xs[i], ys[j], xs[i + 1] - xs[i], ys[j + 1] - ys[j])
            for j in range(rows) for i in range(cols)]


# -- on the workers -------------------------------------------------------------------------

@dataclass(frozen=True)
class Job:
    """What every task of one render_frames call shares (small: paths and options)."""

    token: str
    scene_path: str
    overrides: dict[str, Any]
    fps: float
    frames_text: str
    backend: str = "opencl"
    dtype: str = "half"
    render_options: dict[str, Any] = field(default_factory=dict)
    access: FileAccess = UNCONFINED


_SCENE: list[tuple[tuple[str, int], Any]] = []  # this worker's latest frame scene


def _scene(job: Job, frame: int) -> Any:
    """The scene of ``frame``, loaded here (so its beams are generated here); the latest is
    kept, for the next tile of the same frame on this worker."""
    key = (job.token, frame)
    if _SCENE and _SCENE[0][0] == key:
        return _SCENE[0][1]
    _SCENE.clear()
    scene = load_frame(job.scene_path, job.overrides, frame, job.fps, job.access)
    _SCENE.append((key, scene))
    return scene


def _programs() -> int:
    from ..renderer import opencl
    return len(opencl._PROGRAMS)


def _failed(frame: int, exc: BeamslError) -> dict[str, Any]:
    return {"frame": frame, "error": f"frame {frame}: {exc.message}", "where": exc.where}


def probe_task(job: Job, frame: int) -> dict[str, Any]:
    """Load ``frame``'s scene: its size, render tile, output, and the shader's warnings."""
    try:
        scene = _scene(job, frame)
    except BeamslError as exc:
        return _failed(frame, exc)
    sh = scene.shader
    return {"frame": frame, "width": scene.camera.width, "height": scene.camera.height,
            "channels": scene.output_channels(job.render_options.get("layers", ())),
            "tile": scene.options.tile, "output": scene.output,
            "warnings": [format_diagnostic(d, sh.sources) for d in sh.diagnostics],
            "pid": os.getpid()}


def frame_task(job: Job, frame: int, path: str) -> dict[str, Any]:
    """Render ``frame`` and write it to ``path`` atomically."""
    t0 = time.perf_counter()
    built = _programs()
    try:
        scene = _scene(job, frame)
        render_frame(scene, frame, job.fps, job.frames_text, path, job.backend, job.dtype,
                     job.render_options)
    except BeamslError as exc:
        return _failed(frame, exc)
    finally:
        _SCENE.clear()
    return {"frame": frame, "path": path, "seconds": time.perf_counter() - t0,
            "pid": os.getpid(), "built": _programs() - built}


def tile_task(job: Job, frame: int, rect: tuple[int, int, int, int]) -> dict[str, Any]:
    """Render the ``rect`` = (x, y, w, h) tile of ``frame``: its image and layers."""
    t0 = time.perf_counter()
    built = _programs()
    try:
        scene = _scene(job, frame)
        tile = replace(scene, camera=scene.camera.crop(*rect))
        res = tile.render(job.backend, **job.render_options)
    except BeamslError as exc:
        return _failed(frame, exc)
    seconds = time.perf_counter() - t0
    return {"frame": frame, "rect": rect, "image": res.image, "layers": res.layers,
            "meta": image_metadata(scene, res, job.backend, seconds), "seconds": seconds,
            "pid": os.getpid(), "built": _programs() - built}


# -- on the client --------------------------------------------------------------------------

@dataclass
class _Frame:
    frame: int
    path: str
    keys: list[str]
    tiles: dict[tuple[int, int, int, int], dict[str, Any]] = field(default_factory=dict)
    started: float = field(default_factory=time.perf_counter)


def render_frames(scene_path: str | os.PathLike[str], frames: str | Iterable[int],
                  output_pattern: str | os.PathLike[str] | None = None, *,
                  client: Any = None, cluster: str = "local",
                  tiles: tuple[int, int] | int | str | None = None,
                  fps: float = DEFAULT_FPS, resume: bool = False,
                  overrides: Mapping[str, Any] | None = None,
                  access: FileAccess = UNCONFINED, backend: str = "opencl",
                  dtype: str = "half", render_options: Mapping[str, Any] | None = None,
                  frames_text: str | None = None, quiet: bool = False,
                  retries: int = DEFAULT_RETRIES,
                  on_warnings: Callable[[list[str]], None] | None = None,
                  on_frame: Callable[[FrameResult], None] | None = None,
                  reports: list[dict[str, Any]] | None = None) -> list[FrameResult]:
    """Render ``frames`` of the scene file ``scene_path`` to ``output_pattern`` as tasks on
    a Dask cluster: ``client`` (a distributed.Client), else one opened for ``cluster``
    (open_client: ``local``, ``local:N``, ``tcp://HOST:PORT``) and closed after.

    Frames, pattern, ``fps``, ``resume``, ``overrides``, ``access``, ``backend``,
    ``dtype``, ``render_options`` (Scene.render's: layers, device) and ``frames_text`` are
    as render_sequence's, and each frame's image and metadata are the ones it writes.
    ``tiles`` (N, ``(cols, rows)`` or their text, tile_rects): each frame is rendered as
    that many tiles, assembled here.  The paths must mean the same on the workers (a
    shared file system).

    ``retries``: how often a task that raised an unexpected error is tried again.  A frame
    that fails (its scene, or all its tries) does not stop the others; after the rest are
    done, a FarmError lists them (``frame N: message``).  Unless ``quiet``, a progress
    bar (frames done, running, failed) and a summary go to stderr.  ``on_warnings`` gets
    the shader's warnings, once (default: printed to stderr); ``on_frame`` each frame's
    FrameResult; ``reports`` (a list) each task's report (worker pid, programs built).
    Returns the frames' results, in frame order.
    """
    scene_path = os.path.abspath(os.fspath(scene_path))
    where = os.fspath(scene_path)
    frame_list, text = frame_list_and_text(frames, frames_text)
    fps = _finite_fps(fps)
    grid = None if tiles is None else parse_tiles(tiles)
    if isinstance(retries, bool) or not isinstance(retries, int) or retries < 0:
        raise BeamslError(f"retries must be a whole number >= 0, got {retries!r}")
    if output_pattern is not None:
        check_pattern(os.fspath(output_pattern))
    job = Job(secrets.token_hex(6), scene_path, sequence_overrides(overrides, where), fps,
              text, backend, dtype, dict(render_options or {}), access)
    if client is None:
        with open_client(cluster) as own:
            return _run(own, job, frame_list, output_pattern, grid, resume, quiet, retries,
                        on_warnings, on_frame, reports, where)
    return _run(client, job, frame_list, output_pattern, grid, resume, quiet, retries,
                on_warnings, on_frame, reports, where)


def _run(client: Any, job: Job, frame_list: list[int],
         output_pattern: str | os.PathLike[str] | None, grid: tuple[int, int] | int | None,
         resume: bool, quiet: bool, retries: int,
         on_warnings: Callable[[list[str]], None] | None,
         on_frame: Callable[[FrameResult], None] | None,
         reports: list[dict[str, Any]] | None, where: str) -> list[FrameResult]:
    from tqdm import tqdm
    t_start = time.perf_counter()
    first = frame_list[0]
    probe = client.submit(probe_task, job, first, key=f"beamsl-probe-{job.token}",
                          retries=retries, pure=False)
    info = _result(probe, first)
    if "error" in info:
        raise BeamslError(info["error"], info["where"] or where)
    if reports is not None:
        reports.append(info)
    if info["warnings"]:
        (on_warnings or _print_lines)(info["warnings"])
    pattern = output_pattern if output_pattern is not None else info["output"]
    if pattern is None:
        raise BeamslError("no output pattern: give one (beamslc render -o OUT.####.exr) or "
                          "'output' in the scene", where)
    if output_pattern is None:
        try:
            check_pattern(pattern, what="the scene's 'output'")
        except BeamslError as exc:
            raise BeamslError(exc.message, where) from None
    paths = {f: os.path.abspath(p) for f, p in _paths(os.fspath(pattern), frame_list).items()}
    width, height, channels = info["width"], info["height"], info["channels"]
    rects = None if grid is None else tile_rects(width, height, grid, info["tile"])

    results: dict[int, FrameResult] = {}
    failures: dict[int, str] = {}
    live: dict[int, _Frame] = {}
    owner: dict[Any, int] = {}
    bar = tqdm(total=len(frame_list), unit="frame", disable=quiet, file=sys.stderr,
               dynamic_ncols=True, mininterval=0.5)

    def say(line: str) -> None:
        if quiet:
            return
        bar.write(line, file=sys.stderr)

    def finish(res: FrameResult) -> None:
        results[res.frame] = res
        bar.update(1)
        if on_frame is not None:
            on_frame(res)

    def fail(frame: int, message: str) -> None:
        if frame in failures:
            return
        failures[frame] = message
        st = live.pop(frame, None)
        if st is not None:
            client.cancel([f for f, fr in owner.items() if fr == frame])
        say(f"{where}: error: {message}")
        bar.update(1)

    futures = []
    for frame in frame_list:
        path = paths[frame]
        t0 = time.perf_counter()
        if resume and frame_is_complete(path, frame, width, height, channels):
            finish(FrameResult(frame, frame / job.fps, path, "skipped",
                               time.perf_counter() - t0))
            continue
        if rects is None:
            key = f"beamsl-frame-{job.token}-{frame}"
            futs = [client.submit(frame_task, job, frame, path, key=key, retries=retries,
                                  pure=False)]
        else:
            futs = [client.submit(tile_task, job, frame, r, retries=retries, pure=False,
                                  key=f"beamsl-tile-{job.token}-{frame}-{r[0]}-{r[1]}")
                    for r in rects]
        live[frame] = _Frame(frame, path, [f.key for f in futs])
        for f in futs:
            owner[f] = frame
        futures += futs
    pending = set(futures)
    try:
        while pending:
            if not quiet:
                bar.set_postfix_str(_status(client, live, failures))
            done = _wait(pending)
            for fut in done:
                pending.discard(fut)
                frame = owner.pop(fut)
                if frame in failures:
                    continue
                if fut.status != "finished":
                    fail(frame, f"frame {frame}: {_task_error(fut)}")
                    continue
                rep = fut.result()
                if "error" in rep:
                    fail(frame, rep["error"])
                    continue
                st = live[frame]
                if rects is None:
                    if reports is not None:
                        reports.append(rep)
                    del live[frame]
                    finish(FrameResult(frame, frame / job.fps, st.path, "written",
                                       time.perf_counter() - st.started))
                    continue
                st.tiles[rep["rect"]] = rep
                if reports is not None:
                    reports.append({k: v for k, v in rep.items()
                                    if k not in ("image", "layers")})
                if len(st.tiles) == len(rects):
                    del live[frame]
                    try:
                        _write_tiled(job, st, rects, width, height)
                    except BeamslError as exc:
                        fail(frame, f"frame {frame}: {exc.message}")
                        continue
                    finish(FrameResult(frame, frame / job.fps, st.path, "written",
                                       time.perf_counter() - st.started))
    except BaseException:
        client.cancel(list(pending))
        bar.close()
        raise
    if not quiet:
        bar.set_postfix_str(_status(client, live, failures))
    bar.close()
    written = sum(r.status == "written" for r in results.values())
    n = len(frame_list)
    if not quiet:
        print(f"sequence {job.frames_text}: {n} frame{'s' * (n != 1)}, wrote {written}, "
              f"skipped {len(results) - written}, failed {len(failures)} "
              f"({time.perf_counter() - t_start:.2f}s)", file=sys.stderr)
    if failures:
        raise FarmError(failures, where)
    return [results[f] for f in frame_list]


def _result(fut: Any, frame: int) -> dict[str, Any]:
    from distributed import wait
    wait([fut])
    if fut.status != "finished":
        raise BeamslError(f"frame {frame}: {_task_error(fut)}")
    return fut.result()


def _wait(pending: set[Any]) -> set[Any]:
    from distributed import wait
    try:
        done, _ = wait(list(pending), timeout=_POLL_S, return_when="FIRST_COMPLETED")
    except TimeoutError:
        return set()
    return set(done)


def _task_error(fut: Any) -> str:
    """A failed task's error in one line: no traceback."""
    if fut.status == "cancelled":
        return "cancelled"
    exc = fut.exception()
    from distributed.scheduler import KilledWorker
    if isinstance(exc, KilledWorker):
        return "its worker died each time it was tried (KilledWorker)"
    if isinstance(exc, BeamslError):
        return exc.message
    return f"{type(exc).__name__}: {_short(exc)}"


def _status(client: Any, live: Mapping[int, _Frame], failures: Mapping[int, str]) -> str:
    try:
        busy = {k for keys in client.processing().values() for k in keys}
        threads = sum(client.nthreads().values())
    except Exception:  # the bar only: a scheduler that does not answer shows no count
        busy, threads = set(), 0
    # 'processing' includes the tasks queued on a worker: at most a thread each runs
    running = min(threads, sum(any(k in busy for k in st.keys) for st in live.values()))
    return f"running {running}, failed {len(failures)}"


def _write_tiled(job: Job, st: _Frame, rects: list[tuple[int, int, int, int]],
                 width: int, height: int) -> None:
    """Assemble a frame's tiles and write it atomically, with the frame's metadata."""
    first = st.tiles[rects[0]]
    image = np.zeros((height, width, 3), dtype=first["image"].dtype)
    layers = {k: np.zeros((height, width) + v.shape[2:], dtype=v.dtype)
              for k, v in first["layers"].items()}
    for x, y, w, h in rects:
        rep = st.tiles[(x, y, w, h)]
        image[y:y + h, x:x + w] = rep["image"]
        for k, v in rep["layers"].items():
            layers[k][y:y + h, x:x + w] = v
    seconds = sum(st.tiles[r]["meta"]["render_time_s"] for r in rects)
    meta = frame_metadata({**first["meta"], "render_time_s": round(seconds, 4)}, st.frame,
                          job.fps, job.frames_text)
    write_frame(st.path, image, layers, meta, job.dtype)


def _print_lines(lines: list[str]) -> None:
    for line in lines:
        print(line, file=sys.stderr)


__all__ = ["DEFAULT_RETRIES", "DEFAULT_WORKERS", "FarmError", "Job", "open_client",
           "parse_cluster", "parse_tiles", "render_frames", "tile_rects"]
