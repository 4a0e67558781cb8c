"""Speed of procedural generation: the generator kernel against the interpreter and against
the render of what it makes.

    python -m benchmarks.generators            # 1e4 / 1e5 / 1e6 particles
    python -m benchmarks.generators --quick    # 1e4 / 1e5

Rows:

- ``sparks``: straight beams from 2-D stratified points on a mesh's surface (a 2x2 plane of
  two triangles), a generator with a cone of random directions (``rand_cone``), noise on
  the radius and a random drop of a quarter of the particles;
- ``chains``: the torch example's fire (``examples/torch/fire.bsl``) on a point emitter,
  16 vertices per particle, a sixteenth of the particles (so as many items), curved beams
  out.

Columns: the emitter's time; the generator kernel's first run in this process (the OpenCL
build: PoCL caches it on disk, so a later process pays less) and its warm run (the render
kernel is built before the table); the
interpreter (float64 NumPy, the reference); the whole ``generate`` call (kernel, checks,
Beams); the render of the result at 640x360 and 1280x720 through the physical shader;
and the largest difference between kernel and interpreter over every output.  Times are
wall-clock seconds, side by side in one process.
"""
from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np

import beamsl
from beamsl.generation.emitters import MeshEmitter, PointEmitter
from beamsl.generation.procedural import generate, run_generator

REPO = Path(__file__).resolve().parent.parent
SPARKS = """
generator sparks(float spread = 0.35)
{
    dir = rand_cone(N, spread, 0);
    length = 0.6 + 1.2 * rand(2);
    radius = 0.01 + 0.02 * noise(P * 4.0);
    power = color(1.0, 0.8, 0.6) * (0.5 + rand(3)) / count * 200;
    if (rand(4) < 0.25)
        drop = true;
}
"""


def _timed(fn: Callable[[], Any]) -> tuple[float, Any]:
    t0 = time.perf_counter()
    out = fn()
    return time.perf_counter() - t0, out


def _max_diff(a: dict[str, np.ndarray], b: dict[str, np.ndarray]) -> float:
    return max(float(np.abs(np.asarray(a[k], float) - np.asarray(b[k], float)).max())
               for k in a if len(a[k]))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args(argv)
    counts = (10_000, 100_000) if args.quick else (10_000, 100_000, 1_000_000)
    plane = MeshEmitter(np.array([[-1, 0, -1], [1, 0, -1], [1, 0, 1], [-1, 0, 1.0]]),
                        np.array([[0, 2, 1], [0, 3, 2]]))
    torch = PointEmitter([[0.0, 0.1, 0.0], [0.05, 0.1, 0.03], [-0.05, 0.1, -0.03]])
    rows = [("sparks", beamsl.compile(SPARKS, filename="sparks.bsl"), plane, 1),
            ("chains", beamsl.compile(REPO / "examples/torch/fire.bsl"), torch, 16)]
    physical = beamsl.compile("shader physical() { }")
    medium = beamsl.Medium(sigma_s=0.2, sigma_a=0.02)
    print("| generator | particles | items | emit s | kernel 1st s | kernel s | interp s | "
          "generate s | beams | render 640x360 s | render 1280x720 s | max |kernel - interp| |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    warm = beamsl.Camera(position=(0, 1.2, 4.0), look_at=(0, 0.4, 0), width=32, height=18)
    beamsl.render(physical, beamsl.Beams([[0, 0, 0]], [[1, 0, 0]], 1, 0.1, 1), warm, medium)
    for name, shader, emitter, vertices in rows:
        first = True
        for n in counts:
            n //= vertices if vertices > 1 else 1  # chains: 16x the items
            t_emit, parts = _timed(lambda: emitter.emit(n, seed=1))
            kw = dict(vertices=vertices, seed=1, time=1.0)
            t_first, _ = _timed(lambda: run_generator(shader, parts, **kw))
            t_kern, got = _timed(lambda: run_generator(shader, parts, **kw))
            t_interp, ref = _timed(lambda: run_generator(shader, parts, backend="interp", **kw))
            t_gen, beams = _timed(lambda: generate(shader, parts, **kw))
            times = []
            for w, h in ((640, 360), (1280, 720)):
                cam = beamsl.Camera(position=(0, 1.2, 4.0), look_at=(0, 0.4, 0), fov=50,
                                    width=w, height=h)
                times.append(_timed(lambda: beamsl.render(physical, beams, cam, medium))[0])
            first_s = f"{t_first:.3f}" if first else "(built)"
            first = False
            print(f"| {name} | {n} | {n * vertices} | {t_emit:.3f} | {first_s} | {t_kern:.3f} "
                  f"| {t_interp:.3f} | {t_gen:.3f} | {len(beams)} | {times[0]:.2f} | "
                  f"{times[1]:.2f} | {_max_diff(got, ref):.1e} |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
