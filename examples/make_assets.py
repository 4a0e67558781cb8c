"""Regenerates the examples' assets: the colour ramp texture and the spiral beam file.

    python examples/make_assets.py
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import OpenImageIO as oiio

import beamsl

HERE = Path(__file__).resolve().parent


def ramp() -> None:
    x = np.linspace(0, 1, 64)
    rgb = np.stack([0.5 + 0.5 * np.cos(2 * np.pi * (x + s)) for s in (0.0, 0.33, 0.67)], -1)
    img = (rgb[None] * 0.5).astype(np.float32)
    buf = oiio.ImageBuf(img)
    buf.set_write_format(oiio.UINT8)
    buf.write(str(HERE / "figure4" / "ramp.png"))


def spirals(n: int = 120, verts: int = 48, seed: int = 3) -> None:
    rng = np.random.default_rng(seed)
    t = np.linspace(0, 1, verts)
    all_v, hue = [], []
    for k in range(n):
        phase = rng.uniform(0, 2 * np.pi)
        turns = rng.uniform(0.6, 1.4)
        r = 0.3 + 2.2 * t * rng.uniform(0.7, 1.1)
        ang = phase + 2 * np.pi * turns * t
        z = rng.normal(0, 0.3) + 0.8 * np.sin(3 * t + phase)
        all_v.append(np.stack([r * np.cos(ang), r * np.sin(ang) * 0.8, z], -1))
        hue.append(rng.uniform(0, 1))
    vertices = np.concatenate(all_v)
    offsets = np.arange(0, n * verts + 1, verts)
    radius = np.tile(0.02 + 0.06 * t, n)
    power = np.full((n * verts, 3), 0.6)
    curves = beamsl.renderer.beams.CurvedBeams(vertices, offsets, radius, power,
                                      attributes={"hue": np.array(hue)})
    beamsl.save_beams(beamsl.Beams(curves=curves), HERE / "revival" / "spirals.npz")


if __name__ == "__main__":
    ramp()
    spirals()
