"""A spot light over a floor in fog: beamsl (beams from 1e6 photons, the floor lit with
shadow rays) against Mitsuba 3's volpath at single scattering (tests/mitsuba_reference.py).
The fog and the floor are compared apart: Mitsuba renders the scene twice, with the floor's
albedo and with a black floor (the fog alone, still ending at the floor)."""
from __future__ import annotations

import numpy as np
import pytest

import beamsl
from beamsl.generation.lights import SpotLight, emit_photons
from beamsl.generation.occluders import Occluders, stop_camera_rays
from beamsl.generation.photons import trace_photons
from beamsl.shading.surfaces import shade_surfaces

from mitsuba_reference import SpotInFog, mitsuba_render

pytest.importorskip("mitsuba")
SPP, SEEDS = 512, 4  # each render: seeds x spp samples a pixel


def _beamsl(s: SpotInFog) -> tuple[np.ndarray, np.ndarray]:
    med = beamsl.Medium(sigma_s=np.asarray(s.sigma_s), sigma_a=s.sigma_a, phase="hg", g=s.g,
                        bounds=s.box)
    spot = SpotLight(list(s.light), [0, -1, 0], intensity=list(s.intensity),
                     cutoff_angle=s.cutoff_angle, beam_width=s.beam_width)
    occ = Occluders()
    occ.add_plane([0, 0, 0], [0, 1, 0], albedo=s.albedo)
    cam = beamsl.Camera(position=s.eye, look_at=s.look_at, fov=s.fov, width=s.width,
                        height=s.height)
    count = 1_000_000
    photons = emit_photons([spot], count, seed=3, bounds=s.box)
    per_sr = count / float(np.mean(spot.power(s.box)) / np.mean(spot.intensity))
    beams = trace_photons(photons, med, bounds=s.box, occluders=occ, max_depth=2,
                          radius=0.045 * (per_sr / 1e4) ** -0.3, seed=3)
    fog = beamsl.render(beamsl.compile("shader physical() { }"), beams,
                        stop_camera_rays(cam, occ), med).image.astype(np.float64)
    return fog, shade_surfaces(cam, occ, [spot], med).radiance


def _blocks(a: np.ndarray, k: int = 4) -> np.ndarray:
    h, w = a.shape[0] // k * k, a.shape[1] // k * k
    return a[:h, :w].reshape(h // k, k, w // k, k, 3).mean(axis=(1, 3))


def test_fog_and_lit_floor_match_mitsuba_volpath() -> None:
    s = SpotInFog()
    seeds = range(1, SEEDS + 1)
    whole = np.array([mitsuba_render(s, SPP, seed) for seed in seeds])
    fog_only = np.array([mitsuba_render(s, SPP, seed, floor_albedo=0.0) for seed in seeds])
    fog, floor = _beamsl(s)

    def rel(a: np.ndarray, b: np.ndarray) -> float:
        return float(np.linalg.norm(a - b) / np.linalg.norm(b))

    # each quantity's total over the image: beamsl's against the seeds' mean, in units of
    # the mean's standard error (Mitsuba's noise), with 0.5 % allowed for the pixel filter
    lines, worst = [], 0.0
    for name, ours, runs in (("fog", fog, fog_only), ("floor", floor, whole - fog_only),
                             ("image", fog + floor, whole)):
        totals = runs.sum(axis=(1, 2))  # (seeds, 3)
        mean, se = totals.mean(axis=0), totals.std(axis=0, ddof=1) / np.sqrt(len(totals))
        diff = ours.sum(axis=(0, 1)) - mean
        lines.append(f"{name} {np.abs(diff / mean).max():.2%} ({np.abs(diff / se).max():.1f} "
                     "s.e.)")
        worst = max(worst, float(np.max(np.abs(diff) / (4.0 * se + 0.005 * mean))))
    m_whole = whole.mean(axis=0)
    noise = float(np.sqrt((whole.var(axis=0, ddof=1) / len(whole)).sum())
                  / np.linalg.norm(m_whole))
    per_pixel, blocks = rel(fog + floor, m_whole), rel(_blocks(fog + floor), _blocks(m_whole))
    print(f"beamsl vs Mitsuba volpath ({SEEDS} x {SPP} spp): totals " + ", ".join(lines)
          + f"; rel L2 per pixel {per_pixel:.2%} (Mitsuba's noise {noise:.2%}), over 4x4 "
          f"blocks {blocks:.2%}")
    assert worst < 1.0
    assert blocks < 0.03
    assert per_pixel < 1.5 * noise + 0.02
