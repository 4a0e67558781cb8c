"""The render kernel's two layouts side by side (docs/kernel.md, "Layouts"): "blocks" (a
work-group per tile, 4x4 pixel blocks; the GPU's) and "spans" (one work-item per tile
queueing each beam's row intervals; the CPU's default), on the benchmark's spot and dense
scenes, whole render and kernel, taken in turn in one process.

    python -m benchmarks.layouts            # about 3 minutes on 2 cores
    python -m benchmarks.layouts --quick    # 30 seconds
"""
from __future__ import annotations

import argparse
import sys
from typing import Sequence

import numpy as np

import beamsl
from beamsl.renderer.opencl import forget_prepared

from . import scenes

FULL = [("spot", 1280, 720, 10000), ("spot", 1280, 720, 100000), ("spot", 1280, 720, 1000000),
        ("spot", 640, 360, 10000), ("dense", 1280, 720, 100000), ("dense", 1920, 1080, 100000),
        ("dense", 1920, 1080, 1000000)]
QUICK = [("spot", 640, 360, 10000), ("spot", 1280, 720, 10000), ("dense", 1280, 720, 100000)]
LAYOUTS = ("blocks", "spans")


def measure(scene_name: str, width: int, height: int, count: int, repeats: int
            ) -> dict[str, tuple[float, float, float]]:
    """Per layout, the median (total, binning, kernel) seconds of ``repeats`` renders, the
    layouts alternating, after a warm-up render of each; checks the images agree."""
    scene = scenes.SpotFog() if scene_name == "spot" else scenes.DenseThin()
    cam = scenes.camera(width, height)
    beams = scene.beams(count, scene.radius(count))
    shader = beamsl.compile(scene.shader_source)
    times: dict[str, list[tuple[float, float, float]]] = {k: [] for k in LAYOUTS}
    images: dict[str, np.ndarray] = {}
    for rep in range(repeats + 1):
        for layout in LAYOUTS:
            forget_prepared()  # a whole render each time, binning included
            res = beamsl.render(shader, beams, cam, scene.medium,
                                options=beamsl.RenderOptions(layout=layout))
            images[layout] = res.image
            if rep:
                s = res.stats
                times[layout].append((s["total_s"], s["bin_s"], s["render_s"]))
    err = scenes.rel_l2(images["spans"], images["blocks"])
    if err > 1e-5:
        raise SystemExit(f"the layouts' images differ: rel L2 {err:.2e}")
    return {k: tuple(np.median(np.array(v), axis=0)) for k, v in times.items()}


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args(argv)
    rows = QUICK if args.quick else FULL
    print("| scene | beams | size | blocks: total / bin / kernel (s) | spans: total / bin / "
          "kernel (s) | kernel blocks / spans |")
    print("|---|---|---|---|---|---|")
    for name, w, h, n in rows:
        t = measure(name, w, h, n, 1 if n >= 1000000 else 3)
        b, s = t["blocks"], t["spans"]
        print(f"| {name} | {n:.0e} | {w}x{h} | {b[0]:.3f} / {b[1]:.3f} / {b[2]:.3f} | "
              f"{s[0]:.3f} / {s[1]:.3f} / {s[2]:.3f} | {b[2] / s[2]:.2f}x |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
