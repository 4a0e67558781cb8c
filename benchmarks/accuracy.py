"""Accuracy of the automatic beam radius: the spot in fog (benchmarks/scenes.py SpotFog),
rendered with the film's filter, against tests/reference.py's float64 quadrature filtered
by the same filter (``--ref-samples`` sub-pixel rays per side, cached on disk).

For each beam count it sweeps hand-picked radii (constant, in pixel footprints at the
scene's centre, 0.5x .. 2x around the automatic factor) and prints the best one and its
error, the automatic radius's error, their ratio, and the automatic render's time:

    .venv/bin/python -m benchmarks.accuracy                  # 128x128, 1e3 .. 1e6 beams
    .venv/bin/python -m benchmarks.accuracy --counts 1e3,1e4 --filter box

Outside CI (1e6 beams take minutes on 2 cores); docs/accuracy.md holds the figures.
"""
from __future__ import annotations

import argparse
import time

import numpy as np

import beamsl
from beamsl.generation.spot import spot_light_beams
from beamsl.renderer import film, radius

from . import scenes

SWEEP = (0.5, 0.63, 0.8, 1.0, 1.25, 1.6, 2.0)  # times the automatic factor


def sub_reference(scene: scenes.SpotFog, size: int, samples: int) -> np.ndarray:
    """The quadrature at ``samples`` x ``samples`` sub-pixel centres per pixel (cached)."""
    cam = scenes.camera(size * samples, size * samples)
    return scene.quadrature(cam, cam.ray_directions(), ["sub", size, samples])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--size", type=int, default=128)
    ap.add_argument("--counts", default="1e3,1e4,1e5,1e6")
    ap.add_argument("--filter", choices=("gaussian", "box"), default="gaussian")
    ap.add_argument("--ref-samples", type=int, default=8)
    args = ap.parse_args(argv)
    scene = scenes.SpotFog()
    shader = beamsl.compile(scene.shader_source)
    size = args.size
    cam = scenes.camera(size, size)
    t0 = time.perf_counter()
    sub = sub_reference(scene, size, args.ref_samples)
    ref = film.develop(sub, size, size, args.filter, 0.5, args.ref_samples)
    print(f"reference: {size}x{size}, {args.filter} filter from {args.ref_samples}^2 "
          f"quadrature rays per pixel ({time.perf_counter() - t0:.1f} s)", flush=True)
    opts = beamsl.RenderOptions(filter=args.filter)
    fp = float(radius.pixel_footprint(cam, float(np.linalg.norm(cam.position))))
    lt = scene.light

    def make(count: int, r: float | None) -> beamsl.Beams:
        return spot_light_beams(lt.position, lt.direction, lt.cone_angle, lt.power,
                                count, r, bounds=scene.bounds, seed=1, camera=cam)

    def err(beams: beamsl.Beams) -> tuple[float, float]:
        t = time.perf_counter()
        img = beamsl.render(shader, beams, cam, scene.medium, options=opts).image
        return scenes.rel_l2(img, ref), time.perf_counter() - t

    print(f"\n| beams | best hand radius | its error | automatic radius (median) | "
          f"automatic error | ratio | automatic s |")
    print("|---|---|---|---|---|---|---|")
    for count in (int(float(c)) for c in args.counts.split(",")):
        t = time.perf_counter()
        auto = make(count, None)
        t_radius = time.perf_counter() - t
        e_auto, t_auto = err(auto)
        c_auto = float(np.median(auto.radius)) / fp
        swept = {c_auto * k: err(make(count, c_auto * k * fp))[0] for k in SWEEP}
        c_best = min(swept, key=swept.__getitem__)
        print(f"| {count:.0e} | {c_best * fp:.4g} ({c_best:.3g} px) | {swept[c_best]:.3%} "
              f"| {c_auto * fp:.4g} ({c_auto:.3g} px) | {e_auto:.3%} "
              f"| {e_auto / swept[c_best]:.2f} | {t_radius + t_auto:.1f} |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
