"""Hashes of the images every example scene and benchmark scene renders to, for proving a
refactor behaviour-preserving: ``python tools/image_hashes.py --write before.json`` on the
old tree, ``--check before.json`` on the new one (exit 1 and the names that differ)."""
from __future__ import annotations

import argparse
import hashlib
import json
import sys
from pathlib import Path
from typing import Callable

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

import beamsl  # noqa: E402
from benchmarks.scenes import CurvedArt, DenseThin, SpotFog, camera  # noqa: E402


def _digest(image: np.ndarray) -> str:
    return hashlib.sha256(np.ascontiguousarray(image, dtype=np.float32).tobytes()).hexdigest()


def renders() -> dict[str, Callable[[], np.ndarray]]:
    """Name -> a function rendering that image (OpenCL and interpreter backends)."""
    out: dict[str, Callable[[], np.ndarray]] = {}
    for path in sorted((REPO / "examples").glob("*/scene.json")):
        for backend in ("opencl", "interp"):
            def run(path: Path = path, backend: str = backend) -> np.ndarray:
                scene = beamsl.load_scene(path, {"size": (160, 90)} if backend == "interp"
                                          else None)
                return scene.render(backend).image
            out[f"{path.parent.name}/{backend}"] = run
    for cls in (SpotFog, CurvedArt, DenseThin):
        for count, (w, h) in ((1000, (320, 180)), (10000, (640, 360))):
            def run_bench(cls: type = cls, count: int = count, w: int = w,
                          h: int = h) -> np.ndarray:
                sc = cls()
                beams = sc.beams(count, sc.radius(count))
                return beamsl.render(beamsl.compile(sc.shader_source), beams, camera(w, h),
                                     sc.medium).image
            out[f"bench-{cls.name}-{count}-{w}x{h}"] = run_bench
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    group = ap.add_mutually_exclusive_group(required=True)
    group.add_argument("--write", metavar="JSON")
    group.add_argument("--check", metavar="JSON")
    args = ap.parse_args()
    hashes = {name: _digest(run()) for name, run in renders().items()}
    if args.write:
        Path(args.write).write_text(json.dumps(hashes, indent=1) + "\n")
        print(f"wrote {len(hashes)} image hashes to {args.write}")
        return 0
    before = json.loads(Path(args.check).read_text())
    differ = [n for n in before if hashes.get(n) != before[n]]
    for name in differ:
        print(f"differs: {name}")
    print(f"{len(before) - len(differ)} of {len(before)} images bit-identical")
    return 1 if differ else 0


if __name__ == "__main__":
    sys.exit(main())
