"""Regenerates the examples' assets: the colour ramp texture, the spiral beam file, the
door crack's polylines (OBJ), Figure 1's spiral and flower curves (USD), Figure 7's
teapot-like mesh (OBJ) and the shot's floor tiles (PNG).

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


def door_crack() -> None:
    """The crack around a door left ajar (its far side and its top and bottom) and a
    keyhole, as an OBJ of polylines: one ``l`` record a curve, as Houdini writes them."""
    x0, x1, y0, y1 = -0.6, 0.6, -1.5, 1.0
    curves = [[(x1, y0, 0.0), (x1, y1, 0.0)],                        # the open side
              [(x0, y1, 0.0), (0.0, y1, 0.0), (x1, y1, 0.0)],         # the top
              [(x0, y0, 0.0), (x1, y0, 0.0)]]                        # under the door
    a = np.linspace(0.0, 2.0 * np.pi, 25)
    cx, cy, r = 0.42, -0.25, 0.035
    curves.append([(cx + r * np.cos(t), cy + r * np.sin(t), 0.0) for t in a])  # keyhole
    curves.append([(cx, cy - r, 0.0), (cx, cy - 3.2 * r, 0.0)])               # its slot
    lines, v = ["# door crack and keyhole: written by examples/make_assets.py"], 0
    for c in curves:
        lines += [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in c]
        lines.append("l " + " ".join(str(v + i + 1) for i in range(len(c))))
        v += len(c)
    (HERE / "door_crack" / "crack.obj").write_text("\n".join(lines) + "\n")


def figure1_curves(seed: int = 5) -> None:
    """Spirals (cubic Catmull-Rom BasisCurves) and flowers (linear rose curves) around a
    room's centre, as a USD layer with widths and displayColor, as from Houdini."""
    from pxr import Gf, Sdf, Usd, UsdGeom, Vt
    rng = np.random.default_rng(seed)
    stage = Usd.Stage.CreateNew(str(HERE / "figure1" / "curves.usda"))
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y)
    UsdGeom.Xform.Define(stage, "/room")

    def define(name: str, kind: str, polys: list[np.ndarray], colors: list[tuple]) -> None:
        c = UsdGeom.BasisCurves.Define(stage, f"/room/{name}")
        c.CreateTypeAttr(kind)
        if kind == "cubic":
            c.CreateBasisAttr("catmullRom")
        c.CreateCurveVertexCountsAttr(Vt.IntArray([len(p) for p in polys]))
        pts = np.concatenate(polys)
        c.CreatePointsAttr(Vt.Vec3fArray([Gf.Vec3f(*map(float, p)) for p in pts]))
        t = np.concatenate([np.linspace(0, 1, len(p)) for p in polys])
        c.CreateWidthsAttr(Vt.FloatArray([float(0.03 + 0.09 * x) for x in t]))
        c.SetWidthsInterpolation(UsdGeom.Tokens.vertex)
        col = c.CreateDisplayColorPrimvar(UsdGeom.Tokens.uniform)
        col.Set(Vt.Vec3fArray([Gf.Vec3f(*c3) for c3 in colors]))

    spirals, scol = [], []
    for k in range(48):
        # out of the chest (near the origin), spiralling up and out into the room
        t = np.linspace(0, 1, 24)
        phase = rng.uniform(0, 2 * np.pi)
        ang = phase + 2 * np.pi * rng.uniform(0.6, 1.6) * t * rng.choice([-1, 1])
        r = 0.1 + rng.uniform(2.0, 4.0) * t
        y = 0.8 + t * rng.uniform(-1.2, 2.2) + 0.3 * np.sin(4 * t + phase)
        spirals.append(np.stack([r * np.cos(ang), y, r * np.sin(ang) * 0.8 - 1.0], -1))
        scol.append((1.0, 0.78, 0.45))
    flowers, fcol = [], []
    for k in range(9):
        t = np.linspace(0, 2 * np.pi, 97)
        petals = 5 + k % 3
        rr = 0.6 * np.cos(petals * t / 2) ** 2 + 0.1
        cx, cy = rng.uniform(-3.0, 3.0), rng.uniform(0.2, 2.6)
        flowers.append(np.stack([cx + rr * np.cos(t), cy + rr * np.sin(t),
                                 np.full_like(t, rng.uniform(-3.0, -1.0))], -1))
        fcol.append((0.55, 0.7, 1.0))
    define("spirals", "cubic", spirals, scol)
    define("flowers", "linear", flowers, fcol)
    stage.GetRootLayer().Save()


def teapot() -> None:
    """A teapot-like mesh for Figure 7, from trimesh's primitives: a body of revolution
    (the Utah teapot's profile, roughly), a lid knob, a spout and a handle."""
    import trimesh
    from trimesh import creation
    # body profile (radius, height) from the base up to the lid, revolved about y
    prof = np.array([[0.0, 0.0], [0.55, 0.0], [0.75, 0.15], [0.85, 0.4], [0.8, 0.65],
                     [0.6, 0.85], [0.35, 0.92], [0.0, 0.95]])
    body = creation.revolve(prof, sections=48)
    body.apply_transform(trimesh.transformations.rotation_matrix(-np.pi / 2, [1, 0, 0]))
    knob = creation.icosphere(subdivisions=2, radius=0.1)
    knob.apply_translation([0, 1.0, 0])
    spout = creation.cylinder(radius=0.09, height=0.7, sections=16)
    spout.apply_transform(trimesh.transformations.rotation_matrix(np.radians(55), [0, 0, 1]))
    spout.apply_translation([-0.95, 0.55, 0])
    handle = creation.torus(major_radius=0.3, minor_radius=0.06, major_sections=32,
                            minor_sections=12)
    handle.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))
    handle.apply_translation([0.85, 0.5, 0])
    mesh = trimesh.util.concatenate([body, knob, spout, handle])
    mesh.export(HERE / "figure7" / "teapot.obj")


def tiles(n: int = 128, count: int = 4) -> None:
    """Stone floor tiles: a warm and a cool albedo in a checkerboard, with darker grout, as
    an sRGB PNG (beamsl decodes it to linear albedos)."""
    x = (np.arange(n) + 0.5) / n * count
    u, v = np.meshgrid(x, x)
    warm, cool, grout = np.array([0.78, 0.66, 0.52]), np.array([0.45, 0.5, 0.55]), 0.18
    check = ((np.floor(u) + np.floor(v)) % 2)[..., None]
    rgb = warm * check + cool * (1 - check)
    edge = np.minimum(np.abs(u - np.round(u)), np.abs(v - np.round(v)))[..., None] < 0.03
    rgb = np.where(edge, grout, rgb).astype(np.float32)
    buf = oiio.ImageBuf(rgb ** (1 / 2.2))  # roughly sRGB-encoded, as a photographed texture
    buf.set_write_format(oiio.UINT8)
    buf.write(str(HERE / "shot" / "tiles.png"))


if __name__ == "__main__":
    ramp()
    spirals()
    door_crack()
    figure1_curves()
    teapot()
    tiles()
