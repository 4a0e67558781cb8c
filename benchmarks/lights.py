"""Convergence of single scattering from Mitsuba-style lights to the float64 quadrature.

    python -m benchmarks.lights            # 1e4 / 1e5 / 1e6 photons, radius sweeps
    python -m benchmarks.lights --quick    # 1e4 / 1e5 photons, a short sweep

Two scenes, each a light inside a fog box ([-3, 3] x [-2.5, 3] x [-3, 3]; sigma_s
(0.15, 0.12, 0.1), sigma_a (0.02, 0.02, 0.03), Henyey-Greenstein g = 0.3) seen by a camera
outside it (40 degrees, 128x72), the light itself a few pixels above the top edge:

- ``spot``: a Mitsuba spot (cutoff 25, beam width 18 degrees: linear falloff between),
  shining down;
- ``point``: a point light.

With the light in the frame, the pixel whose ray passes nearest the light (0.024 away here)
holds 85 % of the image's squared norm (the radiance grows as 1 / distance), and there the
beam estimate is biased until the radius is well below that distance (every beam starts at
the light, so every beam's line passes within 0.024 of that ray; near the spot's apex beams
spill past the cone's edge); the "light in view" table (full run) gives the error with and
without the 7x7 pixels around the light, and the "nearest ray" table that ray's bias
against the radius (it vanishes once r is below about d0 / 16 for the point light and
d0 / 32 for the spot, whose 7-degree falloff ring the kernel blurs by about r / d0 rad).

Beams come from ``emit_photons`` (scrambled Sobol') and ``trace_photons(max_depth=2)``
(single scattering: each photon's beam runs from the light to the box wall), rendered with
the physical shader (``shader physical() { }``, Equation 3) at the pixel centres.  The
error is the relative L2 over the whole image against ``tests/reference.py``'s
``light_single_scatter`` (float64 Gauss-Legendre quadrature, independent of beams; cached
under the benchmark cache folder, see benchmarks/scenes.py).

The radius rule is ``r = RULE_R0 (n_sr / 1e4)^RULE_EXPONENT`` in photons per steradian
``n_sr`` (the count over the light's power / intensity); every count also sweeps a few
multiples of it and benchmarks/scenes.py's spot rule (``0.025 (n / 1e4)^-0.42``, made for
Fibonacci-spiral beams: too small here for the point light).

Last, the generation of 1e6 single-scattered spot beams through an occluder mesh (a
trimesh icosphere of 81 920 triangles, traced by Embree) is timed beside that scene's
render, at 128x72 and 1280x720.
"""
from __future__ import annotations

import argparse
import hashlib
import json
import math
import os
import sys
import time
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

import beamsl
from beamsl.generation.lights import PointLight, SpotLight, emit_photons
from beamsl.generation.photons import trace_photons

from .scenes import REPO, SpotFog, cache_dir, rel_l2

SHADER = "shader physical() { }"
BOUNDS = ((-3.0, -2.5, -3.0), (3.0, 3.0, 3.0))
# The radius rule, in photons per steradian of the light (power / on-axis intensity), fitted
# to the best radii of sweeps at 128x72 (spot 0.035 / 0.0175 / 0.009 at 1e4 / 1e5 / 1e6
# photons, the point light above 0.2 / 0.1 / 0.055): the exponent is shallower than
# benchmarks/scenes.py's -0.42, whose Fibonacci directions are more even than Sobol' ones.
RULE_R0 = 0.045
RULE_EXPONENT = -0.3


def _reference_module() -> Any:
    sys.path.insert(0, str(REPO / "tests"))
    try:
        import reference
    finally:
        sys.path.remove(str(REPO / "tests"))
    return reference


@dataclass(frozen=True)
class LightFog:
    """A light inside a fog box, a camera outside it, and the radius rule."""

    name: str
    light: dict
    sigma_s: tuple[float, float, float] = (0.15, 0.12, 0.1)
    sigma_a: tuple[float, float, float] = (0.02, 0.02, 0.03)
    g: float = 0.3
    bounds: tuple = BOUNDS
    # the light is ~5 pixels above the top edge (see the module docstring)
    eye: tuple[float, float, float] = (0.4, -0.5, 8.0)
    look_at: tuple[float, float, float] = (0.0, -0.75, 0.0)
    fov: float = 40.0
    sweep: tuple[float, ...] = (0.5, 0.71, 1.41, 2.0)

    def make_light(self) -> Any:
        spec = dict(self.light)
        kind = spec.pop("kind")
        return SpotLight(**spec) if kind == "spot" else PointLight(**spec)

    @property
    def medium(self) -> beamsl.Medium:
        return beamsl.Medium(sigma_s=self.sigma_s, sigma_a=self.sigma_a, phase="hg",
                             g=self.g, bounds=self.bounds)

    def camera(self, width: int, height: int) -> beamsl.Camera:
        return beamsl.Camera(position=self.eye, look_at=self.look_at, fov=self.fov,
                             width=width, height=height)

    @property
    def solid_angle(self) -> float:
        """The light's power over its (on-axis) intensity: the solid angle its photons
        spread over (4 pi for a point light, 0.44 sr for the 25 / 18 degree spot)."""
        light = self.make_light()
        return float(np.mean(light.power(self.bounds)) / np.mean(light.intensity))

    def radius(self, count: int, scale: float = 1.0) -> float:
        """This benchmark's rule: r = RULE_R0 (photons per steradian / 1e4)^RULE_EXPONENT."""
        per_sr = count / self.solid_angle
        return scale * RULE_R0 * (per_sr / 1e4) ** RULE_EXPONENT

    def bench_radius(self, count: int) -> float:
        """benchmarks/scenes.py's spot rule, as it is: 0.025 (n / 1e4)^-0.42."""
        return SpotFog().radius(count)

    def beams(self, count: int, radius: float, seed: int = 1, occluders: Any = None,
              sampler: str = "sobol") -> tuple[beamsl.Beams, float]:
        """Single-scattered beams of ``count`` photons, and the seconds it took."""
        t0 = time.perf_counter()
        photons = emit_photons([self.make_light()], count, seed=seed, sampler=sampler,
                               bounds=self.bounds)
        beams = trace_photons(photons, self.medium, bounds=self.bounds, occluders=occluders,
                              max_depth=2, radius=radius, seed=seed)
        return beams, time.perf_counter() - t0

    def reference(self, width: int, height: int, check: bool = False) -> np.ndarray:
        """``light_single_scatter`` at the pixel centres (H, W, 3), cached; ``check``
        recomputes it with 1.5x the nodes and finer panels and prints the difference."""
        ref_mod = _reference_module()
        key = json.dumps([self.light, self.sigma_s, self.sigma_a, self.g, self.bounds,
                          self.eye, self.look_at, self.fov, width, height,
                          (REPO / "tests" / "reference.py").read_text()])
        digest = hashlib.sha256(key.encode()).hexdigest()[:20]
        path = cache_dir() / f"light-{self.name.replace(' ', '-')}-{digest}.npy"
        cam = self.camera(width, height)
        dirs = cam.ray_directions()
        args = (cam.position, dirs, np.inf, self.light, self.sigma_s, self.sigma_a,
                ("hg", self.g), self.bounds)
        if path.exists():
            ref = np.load(path)
        else:
            ref = ref_mod.light_single_scatter(*args)
            tmp = path.with_suffix(f".{os.getpid()}.npy")
            np.save(tmp, ref)
            os.replace(tmp, path)
        if check:
            fine = ref_mod.light_single_scatter(*args, nodes=24, grading=1.5)
            peak = np.abs(ref - fine).max() / np.abs(fine).max()
            print(f"  {self.name}: reference, 16 nodes x2 grading vs 24 nodes x1.5: rel L2 "
                  f"{rel_l2(ref, fine):.2e}, max {peak:.2e} of the peak")
        return ref


SCENES = {
    "spot": LightFog("spot", {"kind": "spot", "position": (0.2, 2.6, -0.3),
                              "direction": (0.15, -1.0, 0.1), "intensity": (12.0, 10.0, 8.0),
                              "cutoff_angle": 25.0, "beam_width": 18.0}),
    "point": LightFog("point", {"kind": "point", "position": (0.31, 2.7, -0.5),
                                "intensity": (1.2, 1.0, 0.8)}),
}


def render(scene: LightFog, beams: beamsl.Beams, width: int, height: int,
           shader: Any) -> tuple[np.ndarray, float]:
    t0 = time.perf_counter()
    image = beamsl.render(shader, beams, scene.camera(width, height), scene.medium).image
    return image, time.perf_counter() - t0


def _fmt_count(n: int) -> str:
    e = int(round(math.log10(n)))
    return f"1e{e}" if 10 ** e == n else f"{n:.2g}"


def _row(scene: LightFog, n: int, label: str, r: float, ref: np.ndarray, width: int,
         height: int, shader: Any, sampler: str = "sobol") -> dict:
    beams, t_gen = scene.beams(n, r, sampler=sampler)
    image, t_ren = render(scene, beams, width, height, shader)
    return {"light": scene.name, "photons": n, "rule": label, "radius": r,
            "sampler": sampler, "beams": len(beams.length), "error": rel_l2(image, ref),
            "gen_s": t_gen, "render_s": t_ren}


def convergence(scene: LightFog, counts: list[int], width: int, height: int, shader: Any,
                sweep: tuple[float, ...], log: list[dict], random_at: int | None) -> None:
    """Rows at each count: the rule's radius, multiples of it, benchmarks/scenes.py's rule;
    at ``random_at`` photons also the rule's radius with independent random photons."""
    ref = scene.reference(width, height, check=True)
    render(scene, scene.beams(8, scene.radius(8))[0], width, height, shader)  # build
    for n in counts:
        rows = [_row(scene, n, "rule", scene.radius(n), ref, width, height, shader)]
        for s in sweep:
            rows.append(_row(scene, n, f"{s:g}x rule", scene.radius(n, s), ref, width, height,
                             shader))
        rows.append(_row(scene, n, "scenes.py rule", scene.bench_radius(n), ref, width,
                         height, shader))
        best = min(rows, key=lambda x: x["error"])
        if n == random_at:
            rows.append(_row(scene, n, "rule, random photons", scene.radius(n), ref, width,
                             height, shader, sampler="random"))
        for row in rows:
            row["best"] = row is best
            tag = " (best)" if row["best"] else ""
            print(f"| {scene.name} | {_fmt_count(n)} | {row['rule']}{tag} | "
                  f"{row['radius']:.4f} | {row['error'] * 100:.3f} % | {row['gen_s']:.2f} | "
                  f"{row['render_s']:.2f} |", flush=True)
            log.append(row)


def in_view(scene: LightFog, counts: list[int], width: int, height: int, shader: Any,
            log: list[dict]) -> None:
    """The same light and medium with the camera looking up at the light (in the frame):
    rel L2 over the image, and without the 7x7 pixels around the light."""
    view = replace(scene, name=f"{scene.name} in view", eye=(0.4, 0.3, 8.5),
                   look_at=(0.0, 0.8, 0.0))
    ref = view.reference(width, height)
    dirs = view.camera(width, height).ray_directions()
    to_light = np.asarray(scene.light["position"], float) - np.asarray(view.eye, float)
    cos = dirs @ (to_light / np.linalg.norm(to_light))
    y0, x0 = np.unravel_index(int(np.argmax(cos)), cos.shape)
    keep = np.ones(cos.shape, bool)
    keep[max(0, y0 - 3):y0 + 4, max(0, x0 - 3):x0 + 4] = False
    for n in counts:
        r = view.radius(n)
        beams, t_gen = view.beams(n, r)
        image, t_ren = render(view, beams, width, height, shader)
        e_all, e_out = rel_l2(image, ref), rel_l2(image[keep], ref[keep])
        share = 1.0 - float(np.sum(ref[keep] ** 2) / np.sum(ref ** 2))
        print(f"| {view.name} | {_fmt_count(n)} | {r:.4f} | ({y0}, {x0}) | {share * 100:.1f} % "
              f"| {e_all * 100:.3f} % | {e_out * 100:.3f} % |", flush=True)
        log.append({"light": view.name, "photons": n, "rule": "rule, light in view",
                    "radius": r, "sampler": "sobol", "beams": len(beams.length),
                    "error": e_all, "error_without_7x7": e_out, "light_pixel": [int(y0), int(x0)],
                    "gen_s": t_gen, "render_s": t_ren, "best": False})


def nearest_ray_bias(scene: LightFog, width: int, height: int, shader: Any, count: int,
                     log: list[dict]) -> None:
    """The in-view camera's ray that passes nearest the light, alone (a 1x1 camera along
    it): the rendered radiance over the quadrature's, for radii from 4 to 1/32 times that
    ray's distance d0 to the light, at ``count`` photons."""
    view = replace(scene, eye=(0.4, 0.3, 8.5), look_at=(0.0, 0.8, 0.0))
    eye = np.asarray(view.eye, float)
    dirs = view.camera(width, height).ray_directions()
    to_light = np.asarray(scene.light["position"], float) - eye
    along = dirs @ to_light
    d0 = np.linalg.norm(to_light - along[..., None] * dirs, axis=-1)
    k = np.unravel_index(int(np.argmin(d0)), d0.shape)
    cam = beamsl.Camera(position=eye, look_at=eye + dirs[k], fov=1.0, width=1, height=1)
    ref = _reference_module().light_single_scatter(
        cam.position, cam.ray_directions(), np.inf, scene.light, scene.sigma_s, scene.sigma_a,
        ("hg", scene.g), scene.bounds)[0, 0]
    cells = []
    for f in (4.0, 2.0, 1.0, 0.5, 0.25, 0.125, 0.0625, 0.03125):
        beams, _ = view.beams(count, f * float(d0[k]))
        got = beamsl.render(shader, beams, cam, view.medium).image[0, 0]
        bias = float(got.astype(np.float64).sum() / ref.sum() - 1.0)
        cells.append(f"{bias * 100:+.1f} %")
        log.append({"light": f"{scene.name} nearest ray", "photons": count,
                    "rule": f"r = {f:g} d0", "radius": f * float(d0[k]), "error": abs(bias),
                    "bias": bias, "d0": float(d0[k]), "best": False})
    print(f"| {scene.name} | {float(d0[k]):.4f} | " + " | ".join(cells) + " |", flush=True)


def occluder_timing(width: int, height: int, shader: Any, count: int,
                    subdivisions: int) -> dict:
    """Generation of ``count`` spot beams through an icosphere mesh, beside the render."""
    import trimesh
    from beamsl.generation.occluders import Occluders

    scene = SCENES["spot"]
    mesh = trimesh.creation.icosphere(subdivisions=subdivisions, radius=0.7)
    mesh.apply_translation((0.3, 0.6, -0.1))
    occ = Occluders()
    occ.add_mesh(mesh, albedo=(0.6, 0.6, 0.6))
    radius = scene.radius(count)
    t0 = time.perf_counter()
    occ.intersect(np.zeros((1, 3)) + (0.0, 2.9, 0.0), np.array([[0.0, -1.0, 0.0]]), np.inf)
    t_build = time.perf_counter() - t0  # Embree's scene, built at the first query
    # best of 2 each: the machine is shared, single timings move by 30 % or more
    gens = [scene.beams(count, radius, occluders=occ) for _ in range(2)]
    beams, t_gen = gens[0][0], min(g[1] for g in gens)
    del gens
    t_gen_free = min(scene.beams(count, radius)[1] for _ in range(2))
    render(scene, scene.beams(8, radius)[0], width, height, shader)
    t_ren = min(render(scene, beams, width, height, shader)[1] for _ in range(2))
    out = {"triangles": len(mesh.faces), "photons": count, "beams": len(beams.length),
           "bvh_s": t_build, "gen_s": t_gen, "gen_no_occluder_s": t_gen_free,
           "render_s": t_ren, "width": width, "height": height}
    print(f"| {len(mesh.faces)} | {_fmt_count(count)} | {width}x{height} | {t_build:.2f} | "
          f"{t_gen:.2f} | {t_gen_free:.2f} | {t_ren:.2f} | {t_gen / t_ren:.2f} |", flush=True)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="1e4 and 1e5 photons only")
    ap.add_argument("--width", type=int, default=128)
    ap.add_argument("--height", type=int, default=72)
    ap.add_argument("--only", choices=sorted(SCENES), help="one light")
    ap.add_argument("--json", help="write the rows here")
    args = ap.parse_args(argv)
    counts = [10_000, 100_000] if args.quick else [10_000, 100_000, 1_000_000]
    t_start = time.perf_counter()
    shader = beamsl.compile(SHADER)
    log: list[dict] = []
    print(f"Convergence at {args.width}x{args.height}, one ray per pixel centre; radius "
          f"rule r = {RULE_R0} (photons per sr / 1e4)^{RULE_EXPONENT}:")
    for name, scene in SCENES.items():
        if args.only and name != args.only:
            continue
        print(f"  {name}: {scene.solid_angle:.4f} sr, r = {scene.radius(10_000):.4f} at 1e4 "
              "photons")
    print()
    print("| light | photons | radius from | radius | rel L2 | generation s | render s |")
    print("|---|---|---|---|---|---|---|")
    for name, scene in SCENES.items():
        if args.only and name != args.only:
            continue
        sweep = (0.5, 2.0) if args.quick else scene.sweep
        convergence(scene, counts, args.width, args.height, shader, sweep, log, max(counts))
    if not args.quick:
        print()
        print("Light in view (camera looking up at it), the rule's radius; 'share': the "
              "7x7 pixels' share of the reference's squared norm:")
        print()
        print("| scene | photons | radius | light at pixel | share | rel L2 | rel L2 without "
              "the 7x7 pixels |")
        print("|---|---|---|---|---|---|---|")
        for name, scene in SCENES.items():
            if args.only and name != args.only:
                continue
            in_view(scene, counts[1:], args.width, args.height, shader, log)
        print()
        print("The ray nearest the light alone, 1e6 photons: rendered / quadrature - 1 "
              "against the radius r in units of that ray's distance d0 to the light:")
        print()
        print("| light | d0 | r = 4 d0 | 2 d0 | d0 | d0 / 2 | d0 / 4 | d0 / 8 | d0 / 16 | "
              "d0 / 32 |")
        print("|---|---|---|---|---|---|---|---|---|---|")
        for name, scene in SCENES.items():
            if args.only and name != args.only:
                continue
            nearest_ray_bias(scene, args.width, args.height, shader, 1_000_000, log)
    print()
    print("Generation through an occluder mesh (spot, single scattering) beside the render "
          "(best of 2 each):")
    print()
    print("| triangles | photons | render res | BVH build s | generation s | generation "
          "without occluder s | render s | generation / render |")
    print("|---|---|---|---|---|---|---|---|")
    occ = [occluder_timing(args.width, args.height, shader,
                           100_000 if args.quick else 1_000_000, 6)]
    if not args.quick:
        occ.append(occluder_timing(1280, 720, shader, 1_000_000, 6))
    verdict = [r for r in log if r["rule"] in ("rule", "scenes.py rule")
               and r["photons"] == max(counts)]
    print()
    if max(counts) < 1_000_000:
        print("(the issue's target, < 0.5 % at 1e6 photons, needs the full run)")
    for r in verdict:
        print(f"{r['light']}: {_fmt_count(r['photons'])} photons, {r['rule']}, radius "
              f"{r['radius']:.4f}: {r['error'] * 100:.3f} % "
              f"({'below' if r['error'] < 0.005 else 'NOT below'} 0.5 %)")
    print(f"\nWhole run: {time.perf_counter() - t_start:.0f} s")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"convergence": log, "occluders": occ}, fh, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
