"""Frames per minute on a local Dask cluster against its worker count, and what a task
costs over a plain in-process render of the same frame (docs/farm.md).

    python -m benchmarks.farm              # 8 frames of examples/sphere_shadow at 192x108
    python -m benchmarks.farm --quick      # 4 frames at 128x72

The scene has beams (20 000 photons from a spot, two bounces) and lit surfaces (a sphere's
shadow on a floor).  Every row is warm: the in-process row after one frame rendered in
this process, the cluster rows after each worker has rendered one frame (so no row pays
the one-off kernel build).  ``in-process`` is render_sequence in this process; ``local:N``
is render_frames on a LocalCluster of N single-threaded workers (PoCL given cores / N
threads each); ``tiles`` renders one frame as 4 tiles on 2 workers.  Each render_frames
call first loads the scene on a worker (its size; the probe row).  The task overhead is
the wall time of one frame task on a warm 1-worker cluster (submit, load the scene there,
render, write, report back) less the same frame's load, render and write here.  Every
figure is the median of ``--repeats`` runs; the machine's load average is printed too,
since other processes on the cores move every figure.
"""
from __future__ import annotations

import argparse
import os
import secrets
import statistics
import tempfile
import time
from dataclasses import replace
from pathlib import Path
from typing import Callable

from beamsl.io.farm import Job, frame_task, open_client, probe_task, render_frames
from beamsl.io.sequence import (DEFAULT_FPS, load_frame, render_frame, render_sequence,
                                sequence_overrides)

ROOT = Path(__file__).resolve().parent.parent
SCENE = ROOT / "examples" / "sphere_shadow" / "scene.json"


def _fpm(frames: int, seconds: float) -> float:
    return 60.0 * frames / seconds


def _median(fn: Callable[[], None], repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="4 frames at 128x72")
    ap.add_argument("--repeats", type=int, default=3, help="repeats of each timing (median)")
    args = ap.parse_args()
    n, size = (4, (128, 72)) if args.quick else (8, (192, 108))
    reps = max(1, args.repeats)
    ov = {"size": size}
    frames = f"1-{n}"
    load_before = os.getloadavg()[0]
    rows: list[tuple[str, int, int, float]] = []
    one: dict[str, float] = {}
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        render_sequence(SCENE, [100], out / "warm.####.exr", overrides=ov, quiet=True)
        dt = _median(lambda: render_sequence(SCENE, frames, out / "seq.####.exr",
                                             overrides=ov, quiet=True), reps)
        rows.append(("in-process", 1, n, dt))
        job = Job("bench", str(SCENE), sequence_overrides(ov), DEFAULT_FPS, "1")
        target = str(out / "plain.0001.exr")

        def plain() -> None:
            scene = load_frame(SCENE, job.overrides, 1, DEFAULT_FPS)
            render_frame(scene, 1, DEFAULT_FPS, "1", target, "opencl", "half", {})
        one["plain"] = _median(plain, reps)

        for workers in (1, 2):
            with open_client(f"local:{workers}") as client:
                client.wait_for_workers(workers)
                render_frames(SCENE, range(100, 100 + workers), out / "w.####.exr",
                              client=client, overrides=ov, quiet=True)  # a build on each
                dt = _median(lambda: render_frames(SCENE, frames, out / "c.####.exr",
                                                   client=client, overrides=ov, quiet=True),
                             reps)
                rows.append((f"local:{workers}", workers, n, dt))
                if workers == 1:
                    task = str(out / "task.0001.exr")
                    one["task"] = _median(lambda: client.submit(
                        frame_task, job, 1, task, pure=False).result(), reps)
                    one["probe"] = _median(lambda: client.submit(
                        probe_task, replace(job, token=secrets.token_hex(4)), 1,
                        pure=False).result(), reps)
                else:
                    dt = _median(lambda: render_frames(SCENE, [1], out / "t.####.exr",
                                                       client=client, overrides=ov,
                                                       quiet=True, tiles=4), reps)
                    rows.append(("local:2, 4 tiles", 2, 1, dt))

    print(f"farm benchmark: {SCENE.relative_to(ROOT)} at {size[0]}x{size[1]}, {n} frames, "
          f"{os.cpu_count()} CPU cores, load average {load_before:.1f} before and "
          f"{os.getloadavg()[0]:.1f} after; medians of {reps}")
    print()
    print(f"| {'run':<18} | workers | frames | {'seconds':>8} | frames / min |")
    print(f"|{'-' * 20}|---------|--------|{'-' * 10}|--------------|")
    for name, w, k, dt in rows:
        print(f"| {name:<18} | {w:>7} | {k:>6} | {dt:>8.2f} | {_fpm(k, dt):>12.1f} |")
    print()
    print("| one frame                                          | seconds |")
    print("|----------------------------------------------------|---------|")
    print(f"| in-process: load, render, write                    | {one['plain']:>7.3f} |")
    print(f"| as a task on a warm 1-worker cluster, submit->done | {one['task']:>7.3f} |")
    print(f"| task overhead                                      "
          f"| {one['task'] - one['plain']:>7.3f} |")
    print(f"| once per render_frames call: the probe (a load)    | {one['probe']:>7.3f} |")


if __name__ == "__main__":
    main()
