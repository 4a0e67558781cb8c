"""The numerical-stability cases of docs/numerics.md: scenes, tolerances and exact answers.

Each ``Case`` builds a tiny scene that is rendered by the OpenCL kernel (float32) and the
float64 interpreter. ``measure`` returns three errors, each ``max |A - B| / max(max |B|,
1e-30)`` over every pixel and channel (relative to the reference image's peak):

- kernel vs interpreter (bounded by ``kernel_tol``);
- interpreter vs the exact answer (bounded by ``exact_tol``), where one exists;
- kernel vs the exact answer (reported);

and, for the tube cases, ``sample_radiance`` (the float64 per-pair sample of
``beamsl.renderer.geometry`` assembled into the physical product, with the eye transmittance averaged
over the clipped chord) against the exact answer (bounded by ``sample_tol``) and, with
sigma_t = 0 in both, the geometry alone (bounded by ``GEOMETRY_TOL``).

The exact answer for geometry cases is ``tube_radiance``: the line integral, in float64
Gauss-Legendre quadrature, through the *tube* whose perpendicular line integrals are the
1D beam kernel (the Abel inverse of k: box ``1 / (2 pi r sqrt(r^2 - rho^2))``, Epanechnikov
``3 / (2 pi r^2) sqrt(1 - rho^2 / r^2)``), cut by the beam's end planes, the eye and the ray
end, with the transmittances at every point. For an infinite beam and no extinction it
equals Equation 3 at every angle, and without extinction docs/geometry.md's sample equals
it for any beam; where the renderer differs from it the difference is the bias of a policy
(Equation 3's transmittances taken at the closest approach t* over a whole chord, the
skewness term of the moment-matched average over a clipped one) and is measured, not
hidden.

``laser_sum`` / ``laser_exact`` give the laser-in-fog identity: a collimated beam crossing
a row of pixel rays, the row summed with each pixel's world width along the common
perpendicular, equals ``sigma_s rho Phi T_beam T_eye / sin(theta)`` for any normalised kernel.

Shaders are compiled once (``shader``) and scenes render unspecialised by default, so the
whole suite builds a handful of kernels.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from functools import lru_cache
from typing import Any, Callable

import numpy as np

import beamsl
from beamsl import Beams, Camera, Medium, RenderOptions
from beamsl.compiler.opencl_kernel import ACC_BLOCK
from beamsl.lang.semantics import FLT_MIN
from beamsl.renderer.geometry import beam_samples
from reference import camera_rays, camera_tmax, laser_identity, phase_value

F32_UNIT = 2.0 ** -24  # float32 unit roundoff
ERROR_FLOOR = 1e-30
# sample_radiance vs tube_radiance without extinction: the per-pair geometry alone
GEOMETRY_TOL = 1e-9

SHADER_SOURCES: dict[str, str] = {
    "physical": "shader physical() { }",
    # ft varies with the world position P: a float32 world coordinate costs ulp(|P|).
    "world": """shader world()
{
    ft = power * beam_kernel(u, radius) * (1.0 + 0.5 * sin(3.0 * (P.x + P.y + P.z)));
}""",
    # every edge of the defined math, from varying inputs so nothing folds away
    "edges": """shader edges(int which = 0 [[ interactive ]])
{
    float x = u / radius;
    float zero = x - x;
    float neg = -1.0 - x;
    float r = 0.0;
    if (which == 0) r = 1.0 / zero;
    if (which == 1) r = x % zero;
    if (which == 2) r = fmod(x, zero);
    if (which == 3) r = mod(x, zero);
    if (which == 4) r = log(neg);
    if (which == 5) r = log(zero);
    if (which == 6) r = log2(neg);
    if (which == 7) r = log10(zero);
    if (which == 8) r = sqrt(neg);
    if (which == 9) r = inversesqrt(zero);
    if (which == 10) r = pow(zero, zero);
    if (which == 11) r = pow(neg, 0.5);
    if (which == 12) r = pow(neg, 3.0);
    if (which == 13) r = pow(zero, -1.0);
    if (which == 14) r = acos(2.0 + x);
    if (which == 15) r = acos(neg - 1.0);
    if (which == 16) r = asin(neg - 1.0);
    if (which == 17) r = exp(100.0 + x);
    if (which == 18) r = atan2(zero, zero);
    if (which == 19) r = length(normalize(vector(zero)));
    if (which == 20) r = smoothstep(x, x, x);
    if (which == 21) r = float(int(1e20 * (1.0 + x)));
    radiance = color(r, 1.0, x);
}""",
}

# (expression as written in the shader, its defined value as a function of x = u/radius)
EDGE_MATH: tuple[tuple[str, Callable[[np.ndarray], np.ndarray]], ...] = (
    ("1.0 / 0", lambda x: 0 * x),
    ("x % 0", lambda x: 0 * x),
    ("fmod(x, 0)", lambda x: 0 * x),
    ("mod(x, 0)", lambda x: 0 * x),
    ("log(-1 - x)", lambda x: 0 * x + math.log(FLT_MIN)),
    ("log(0)", lambda x: 0 * x + math.log(FLT_MIN)),
    ("log2(-1 - x)", lambda x: 0 * x + math.log2(FLT_MIN)),
    ("log10(0)", lambda x: 0 * x + math.log10(FLT_MIN)),
    ("sqrt(-1 - x)", lambda x: 0 * x),
    ("inversesqrt(0)", lambda x: 0 * x),
    ("pow(0, 0)", lambda x: 0 * x + 1.0),
    ("pow(-1 - x, 0.5)", lambda x: 0 * x),
    ("pow(-1 - x, 3)", lambda x: -(1.0 + x) ** 3),
    ("pow(0, -1)", lambda x: 0 * x),
    ("acos(2 + x)", lambda x: 0 * x),
    ("acos(-2 - x)", lambda x: 0 * x + math.pi),
    ("asin(-2 - x)", lambda x: 0 * x - math.pi / 2),
    ("exp(100 + x)", lambda x: 0 * x + math.exp(88.0)),
    ("atan2(0, 0)", lambda x: 0 * x),
    ("length(normalize(vector(0)))", lambda x: 0 * x),
    ("smoothstep(x, x, x)", lambda x: 0 * x + 1.0),
    ("float(int(1e20 (1 + x)))", lambda x: 0 * x + float(2 ** 31 - 1)),
)


@lru_cache(maxsize=None)
def shader(name: str) -> beamsl.Shader:
    """The compiled shader ``name`` of SHADER_SOURCES (compiled once per process)."""
    return beamsl.compile(SHADER_SOURCES[name], filename=f"<{name}>")


# ------------------------------------------------------------------ scenes

@dataclass
class Scene:
    """One render: beams, camera, medium, shader (by name) and render settings."""

    beams: Beams
    camera: Camera
    medium: Medium
    shader: str = "physical"
    params: dict[str, Any] = field(default_factory=dict)
    kernel: str = "epanechnikov"
    lanes: int = 16
    specialise: bool = False

    def options(self, **extra: Any) -> RenderOptions:
        """The RenderOptions of this scene (``extra`` overrides fields)."""
        return RenderOptions(**{"kernel": self.kernel, "lanes": self.lanes,
                                "specialise": self.specialise, **extra})

    def render(self, backend: str) -> np.ndarray:
        """The image as float64 (H, W, 3) from ``backend`` ("opencl" or "interp")."""
        res = beamsl.render(shader(self.shader), self.beams, self.camera, self.medium,
                            self.params, options=self.options(), backend=backend)
        return np.asarray(res.image, dtype=np.float64)


def unit(v: Any) -> np.ndarray:
    v = np.asarray(v, dtype=np.float64)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def beams_through(mids: Any, dirs: Any, length: Any, radius: Any, power: Any = 1.0,
                  **kw: Any) -> Beams:
    """Straight beams whose midpoints are ``mids``."""
    mids = np.atleast_2d(np.asarray(mids, dtype=np.float64))
    dirs = unit(np.atleast_2d(dirs))
    length = np.broadcast_to(np.asarray(length, dtype=np.float64), (len(mids),))
    start = mids - 0.5 * length[:, None] * dirs
    return Beams(start=start, direction=dirs, length=length, radius=radius, power=power, **kw)


def view(width: int = 17, height: int = 17, fov: float = 40.0, position: Any = (0, 0, 0),
         look: Any = (0, 0, -1), **kw: Any) -> Camera:
    """A level camera; odd sizes put a pixel ray exactly along the view direction."""
    p = np.asarray(position, dtype=np.float64)
    return Camera(position=p, look_at=p + np.asarray(look, dtype=np.float64), fov=fov,
                  width=width, height=height, **kw)


FOG = Medium(sigma_s=[0.3, 0.2, 0.1], sigma_a=[0.02, 0.05, 0.1])
FOG_HG = Medium(sigma_s=[0.3, 0.2, 0.1], sigma_a=[0.02, 0.05, 0.1], phase="hg", g=0.6)
# thin enough that transmittance hardly varies along a 10-long chord: isolates geometry
HAZE = Medium(sigma_s=[0.02, 0.015, 0.01], sigma_a=[0.002, 0.002, 0.002], phase="hg", g=0.6)
POWER = [[1.0, 0.7, 0.4]]


def _rot(v: Any, axis: Any, angle: float) -> np.ndarray:
    """Rodrigues rotation of ``v`` about ``axis`` by ``angle`` (float64)."""
    v, k = np.asarray(v, dtype=np.float64), unit(axis)
    return (v * math.cos(angle) + np.cross(k, v) * math.sin(angle)
            + k * (k @ v) * (1.0 - math.cos(angle)))


def oblique_beams() -> Beams:
    """Three beams crossing the view at assorted angles (the base scene for offsets)."""
    return beams_through([[-0.6, 0.2, -4.0], [0.3, -0.4, -5.5], [0.1, 0.5, -3.0]],
                         [[1.0, 0.3, -0.2], [0.2, 1.0, 0.6], [-0.7, 0.1, 1.0]],
                         [3.0, 4.0, 2.5], [0.35, 0.5, 0.25],
                         [[1.0, 0.7, 0.4], [0.3, 1.0, 0.5], [0.8, 0.2, 1.2]])


def near_parallel(angle: float, backwards: bool = False, offset: float = 0.15,
                  kernel: str = "epanechnikov", medium: Medium = HAZE) -> Scene:
    """A beam along the centre pixel ray (forward or towards the eye) tilted by ``angle``
    rad, passing it at ``offset``; the other pixels see it within 20 degrees."""
    d = _rot([0.0, 0.0, -1.0], [0.0, 1.0, 0.0], angle)
    if backwards:
        d = -d
    b = beams_through([[0.0, offset, -7.0]], [d], 10.0, 0.5, POWER)
    return Scene(b, view(fov=40.0), medium, kernel=kernel)


def scaled(scene: Scene, s: float) -> Scene:
    """Every length times ``s`` and sigma over ``s``: the image scales by 1/s^2."""
    b = scene.beams
    cam = scene.camera
    m = scene.medium
    return replace(scene, beams=Beams(start=b.start * s, direction=b.direction,
                                      length=b.length * s, radius=b.radius * s, power=b.power),
                   camera=view(cam.width, cam.height, cam.fov, np.asarray(cam.position) * s,
                               np.asarray(cam.look_at) - np.asarray(cam.position)),
                   medium=Medium(m.sigma_s / s, m.sigma_a / s, m.phase, m.g))


def offset_scene(scene: Scene, shift: Any) -> Scene:
    """The scene moved by ``shift`` (camera and beams)."""
    shift = np.asarray(shift, dtype=np.float64)
    b, cam = scene.beams, scene.camera
    return replace(scene, beams=Beams(start=b.start + shift, direction=b.direction,
                                      length=b.length, radius=b.radius, power=b.power),
                   camera=Camera(position=np.asarray(cam.position) + shift,
                                 look_at=np.asarray(cam.look_at) + shift, up=cam.up,
                                 fov=cam.fov, width=cam.width, height=cam.height))


def base_scene(**kw: Any) -> Scene:
    return Scene(oblique_beams(), view(16, 16, 50.0), FOG, **kw)


def long_scene(medium: Medium = FOG, s: float = 1.0) -> Scene:
    """Three 40-long beams across the view, starting 6 before its middle (start caps and far
    ends outside the view, no grazing rays), every length scaled by ``s``."""
    d = unit([[1.0, 0.3, -0.2], [0.2, 1.0, 0.1], [-1.0, 0.4, 0.15]])
    mids = np.array([[-0.5, 0.2, -4.0], [0.4, -0.3, -5.5], [0.1, 0.6, -3.0]])
    b = Beams(start=mids - 6.0 * d, direction=d, length=40.0, radius=[0.35, 0.5, 0.25],
              power=[[1.0, 0.7, 0.4], [0.3, 1.0, 0.5], [0.8, 0.2, 1.2]])
    return scaled(Scene(b, view(16, 16, 50.0), medium), s)


def many_beams(n: int = 1_000_000, seed: int = 7) -> Scene:
    """``n`` beams crossing the single pixel ray of a 1x1 image, at depths 2..10."""
    rng = np.random.default_rng(seed)
    depth = rng.uniform(2.0, 10.0, n)
    phi = rng.uniform(0.0, 2.0 * np.pi, n)
    d = np.stack([np.cos(phi), np.sin(phi), rng.uniform(-0.3, 0.3, n)], axis=1)
    side = unit(np.cross(d, [0.0, 0.0, 1.0]))
    mids = np.stack([np.zeros(n), np.zeros(n), -depth], axis=1)
    mids += rng.uniform(-0.3, 0.3, n)[:, None] * side
    b = beams_through(mids, d, 4.0, 0.5, rng.uniform(0.5, 1.5, (n, 3)))
    return Scene(b, view(1, 1, 30.0), FOG)


def accumulation_bound(n: int) -> float:
    """Worst-case relative error of the kernel's sum of ``n`` positive terms in float32:
    ACC_BLOCK-term partial sums, then a running total of the partial sums."""
    return (ACC_BLOCK + math.ceil(n / ACC_BLOCK)) * F32_UNIT


# ------------------------------------------------------------------ the tube reference

_GL_X, _GL_W = np.polynomial.legendre.leggauss(16)
_PARALLEL_SIN = 1e-13


def _tube_density(kernel: str, r: float, rho: float) -> float:
    if rho >= r:
        return 0.0
    if kernel == "box":
        return 1.0 / (2.0 * np.pi * r * math.sqrt(r * r - rho * rho))
    return 3.0 / (2.0 * np.pi * r * r) * math.sqrt(1.0 - (rho / r) ** 2)


def _graded(t0: float, t1: float, rate: float) -> list[float]:
    """Panel edges from t0, doubling from half a decay length, so each panel sees the
    transmittance fall by at most a bounded factor relative to its own start."""
    if rate <= 0.0 or (t1 - t0) * rate <= 1.0:
        return [t0, t1]
    edges, g = [t0], 0.5 / rate
    while t0 + g < t1:
        edges.append(t0 + g)
        g *= 2.0
    return edges + [t1]


def tube_nodes(a: np.ndarray, w: np.ndarray, d: np.ndarray, length: float, r: float,
               tmax: float, kernel: str, rate: float = 0.0
               ) -> tuple[np.ndarray, np.ndarray, float, float]:
    """Quadrature over the part of the ray inside the finite tube: (t, weights, cos_ad,
    dot(d, w)), ``weights @ g(t)`` ~ int f(rho(t)) g(t) dt for smooth g.

    ``a``: unit ray direction from the eye; ``w``: beam start minus eye; ``d``: unit beam
    direction; ``rate``: the decay rate of g, which grades the panels. Inside the tube
    ``t = t* + c sin(phi)`` makes the integrand smooth (the box density's wall singularity
    cancels), so Gauss-Legendre panels in phi converge fast.
    """
    none = (np.zeros(0), np.zeros(0), 0.0, 0.0)
    cad = float(a @ d)
    # a - (a.d) d as d x (a x d), with a x d = (a -+ d) x d: exact for (anti)parallel pairs
    a_p = np.cross(d, np.cross(a - math.copysign(1.0, cad) * d, d))
    sin_t = float(np.linalg.norm(a_p))
    wd = float(w @ d)
    w_p = w - wd * d
    lo, hi = 0.0, float(tmax)
    if cad != 0.0:
        ta, tb = wd / cad, (length + wd) / cad
        lo, hi = max(lo, min(ta, tb)), min(hi, max(ta, tb))
    elif not (length > 0.0 and 0.0 <= -wd <= length):
        return none
    phi_lo = phi_hi = None
    if sin_t > _PARALLEL_SIN:
        tstar = float(a_p @ w_p) / (sin_t * sin_t)
        u2 = float(np.sum((w_p - tstar * a_p) ** 2))
        if u2 >= r * r:
            return none
        c = math.sqrt(r * r - u2) / sin_t
        # an end on the tube wall is phi = -+pi/2 exactly (arcsin loses digits near 1)
        phi_lo = -0.5 * np.pi if tstar - c >= lo else None
        phi_hi = 0.5 * np.pi if tstar + c <= hi else None
        lo, hi = max(lo, tstar - c), min(hi, tstar + c)
    else:
        rho = float(np.linalg.norm(w_p))
        if rho >= r:
            return none
    if not hi > lo:
        return none
    edges = _graded(lo, hi, rate)
    ts, ws = [], []
    for e0, e1 in zip(edges[:-1], edges[1:]):
        if sin_t > _PARALLEL_SIN:
            p0 = phi_lo if (e0 == lo and phi_lo is not None) else math.asin(
                min(1.0, max(-1.0, (e0 - tstar) / c)))
            p1 = phi_hi if (e1 == hi and phi_hi is not None) else math.asin(
                min(1.0, max(-1.0, (e1 - tstar) / c)))
            pe = np.linspace(p0, p1, max(1, math.ceil((p1 - p0) / 0.25)) + 1)
            half = 0.5 * (pe[1:] - pe[:-1])
            phi = (0.5 * (pe[1:] + pe[:-1]))[:, None] + half[:, None] * _GL_X
            if kernel == "box":
                dens = np.full_like(phi, 1.0 / (2.0 * np.pi * r * sin_t))
            else:
                dens = 3.0 * sin_t * c * c * np.cos(phi) ** 2 / (2.0 * np.pi * r ** 3)
            ws.append((half[:, None] * _GL_W * dens).ravel())
            ts.append((tstar + c * np.sin(phi)).ravel())
        else:
            half = 0.5 * (e1 - e0)
            ts.append(0.5 * (e0 + e1) + half * _GL_X)
            ws.append(half * _GL_W * _tube_density(kernel, r, rho))
    return np.concatenate(ts), np.concatenate(ws), cad, wd


def tube_ray(a: np.ndarray, w: np.ndarray, d: np.ndarray, length: float, r: float,
             tmax: float, sigma_t: np.ndarray, kernel: str) -> np.ndarray:
    """int_0^tmax f(rho(t)) exp(-sigma_t s(t)) exp(-sigma_t t) dt over the tube (3,)
    (``tube_nodes``)."""
    sigma_t = np.asarray(sigma_t, dtype=np.float64)
    rate = float(np.max(sigma_t)) * (1.0 + abs(float(a @ d)))
    t, wts, cad, wd = tube_nodes(a, w, d, length, r, tmax, kernel, rate)
    if t.size == 0:
        return np.zeros(sigma_t.shape)
    s = t * cad - wd
    return wts @ np.exp(-np.multiply.outer(s + t, sigma_t))


def tube_moments(a: np.ndarray, w: np.ndarray, d: np.ndarray, length: float, r: float,
                 tmax: float, kernel: str) -> tuple[float, float, float]:
    """(mass, centroid, variance) in t of the tube density along the ray inside the
    finite tube (mass = int f(rho(t)) dt; zeros where the ray misses it)."""
    t, wts, _, _ = tube_nodes(a, w, d, length, r, tmax, kernel)
    mass = float(np.sum(wts))
    if mass == 0.0:
        return 0.0, 0.0, 0.0
    mean = float(wts @ t) / mass
    return mass, mean, float(wts @ (t - mean) ** 2) / mass


def _phase(m: Medium) -> Any:
    return m.phase if m.phase in ("isotropic", "rayleigh") else (
        "hg" if m.phase in ("hg", "henyey-greenstein") else m.phase, m.g)


def _rays(cam: Camera) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(camera position, unit pixel rays (H, W, 3), ray ends (H, W)) in float64."""
    pos = np.asarray(cam.position, dtype=np.float64)
    dirs = camera_rays(pos, cam.look_at, cam.up, cam.fov, cam.width, cam.height)
    return pos, dirs, camera_tmax(dirs, pos, cam.look_at, cam.depth)


def _radiance_setup(scene: Scene, extinction: bool) -> tuple[Any, ...]:
    """Camera, beams, medium, camera rays (origin, directions, ends), phase values, sigma_t
    and a zero image: what both float64 references start from."""
    b, m = scene.beams, scene.medium
    pos, dirs, tmax = _rays(scene.camera)
    sigma_t = m.sigma_t if extinction else np.zeros_like(m.sigma_t)
    return scene.camera, b, m, pos, dirs, tmax, _phase(m), sigma_t, np.zeros(dirs.shape)


def tube_radiance(scene: Scene, extinction: bool = True) -> np.ndarray:
    """The exact (H, W, 3) image of the physical shader's scene as tube volume integrals
    (``extinction=False``: with sigma_t = 0 in the transmittances, sigma_s kept)."""
    cam, b, m, pos, dirs, tmax, phase, sigma_t, out = _radiance_setup(scene, extinction)
    for i in range(b.n_straight):
        w = b.start[i] - pos
        d = b.direction[i]
        rho = phase_value(phase, -(dirs @ d))
        for y in range(cam.height):
            for x in range(cam.width):
                line = tube_ray(dirs[y, x], w, d, float(b.length[i]), float(b.radius[i]),
                                float(tmax[y, x]), sigma_t, scene.kernel)
                out[y, x] += m.sigma_s * rho[y, x] * b.power[i] * line
    return out


def kernel_1d(kernel: str, r: float, u: np.ndarray) -> np.ndarray:
    """The 1D beam kernel k(u) of docs/geometry.md."""
    if kernel == "box":
        return np.full_like(u, 0.5 / r)
    return 0.75 / r * (1.0 - (u / r) ** 2)


def sinhc(x: np.ndarray) -> np.ndarray:
    """sinh(x) / x, 1 at 0."""
    x = np.asarray(x, dtype=np.float64)
    small = np.abs(x) < 1e-4
    return np.where(small, 1.0 + x * x / 6.0, np.sinh(x) / np.where(small, 1.0, x))


def sample_radiance(scene: Scene, extinction: bool = True) -> np.ndarray:
    """The physical shader's (H, W, 3) image assembled from the float64 per-pair sample of
    ``beamsl.renderer.geometry`` with the eye-side transmittance averaged over the clipped chord:

        sigma_s rho(theta) Phi k(u) inv_sin_theta exp(-sigma_t (v + z))
            * sinhc(sigma_t (1 - cos_theta) chord)

    (z + v grows with slope 1 - cos_theta along the ray; on a clipped chord z is the tube
    density's centroid and ``chord`` sqrt(3) times its standard deviation, so this is the
    density-weighted mean of exp(-sigma_t (z + v)) to second order, exactly where the density
    is constant; chord is 0 where Equation 3 applies). ``extinction=False``: sigma_t = 0,
    the geometry alone.
    """
    cam, b, m, pos, dirs, tmax, phase, sigma_t, out = _radiance_setup(scene, extinction)
    for i in range(b.n_straight):
        r = float(b.radius[i])
        smp = beam_samples(dirs, tmax, b.start[i] - pos, b.direction[i], float(b.length[i]), r,
                           kernel=scene.kernel)
        weight = (phase_value(phase, smp["cos_theta"]) * kernel_1d(scene.kernel, r, smp["u"])
                  * smp["inv_sin_theta"])[..., None]
        slope = ((1.0 - smp["cos_theta"]) * smp["chord"])[..., None]
        eye = (np.exp(-sigma_t * (smp["v"] + smp["z"])[..., None])
               * sinhc(sigma_t * slope))
        out += np.where(smp["hit"][..., None], m.sigma_s * b.power[i] * weight * eye, 0.0)
    return out


# ------------------------------------------------------------------ laser in fog

LASER_WIDTH = 1024      # pixels in the row
LASER_FOOTPRINT = 512   # pixels across the beam (its edges fall on pixel boundaries)
LASER_DEPTH = 10.0
LASER_MEDIUM = Medium(sigma_s=[0.3, 0.2, 0.1], sigma_a=[0.05, 0.05, 0.05], phase="hg", g=0.5)
LASER_POWER = np.array([1.0, 0.6, 0.3])


def _laser_direction(theta_deg: float) -> np.ndarray:
    if theta_deg == 90.0:
        return np.array([0.0, 1.0, 0.0])  # cos(theta) exactly 0
    t = math.radians(theta_deg)
    return np.array([0.0, math.sin(t), math.cos(t)])


def _laser_rays(cam: Camera, edges: np.ndarray) -> np.ndarray:
    x = (2.0 * edges / cam.width - 1.0) * cam.tan_half_fov * cam.aspect
    return unit(np.stack([x, np.zeros_like(x), -np.ones_like(x)], axis=-1))


def _laser_offsets(cam: Camera, d: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """Signed distance along the common perpendicular from the rays at pixel coordinates
    ``edges`` to the beam axis (through (0, 0, -LASER_DEPTH))."""
    n = np.cross(_laser_rays(cam, edges), d)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    return n @ np.array([0.0, 0.0, -LASER_DEPTH])


def laser_scene(theta_deg: float, kernel: str) -> Scene:
    """One beam at scattering angle ``theta_deg`` to the centre of a 1 x LASER_WIDTH row.

    The angular footprint ``alpha`` keeps the per-pixel angle spread (relative error
    alpha^2 cot^2(theta) / 6) below 1e-7; the radius puts the footprint's edges on pixel
    boundaries, so the box kernel's row sum has no edge error.
    """
    d = _laser_direction(theta_deg)
    sin_t = 1.0 if theta_deg == 90.0 else math.sin(math.radians(theta_deg))
    alpha = min(1e-3, 7e-4 * abs(math.tan(math.radians(theta_deg)))) if sin_t < 1 else 1e-3
    # the footprint's edge, pixel coordinate (W + F) / 2, has plane coordinate F k = alpha
    fov = math.degrees(2.0 * math.atan(alpha / LASER_FOOTPRINT))
    cam = Camera(position=(0, 0, 0), look_at=(0, 0, -1), fov=fov, width=LASER_WIDTH, height=1)
    edge = np.array([LASER_WIDTH / 2 + LASER_FOOTPRINT / 2])
    r = abs(float(_laser_offsets(cam, d, edge)[0]))
    length = 8.0 * r / sin_t + 1.0
    b = beams_through([[0.0, 0.0, -LASER_DEPTH]], [d], length, r, [LASER_POWER])
    return Scene(b, cam, LASER_MEDIUM, kernel=kernel)


def laser_sum(scene: Scene, image: np.ndarray) -> np.ndarray:
    """The row summed with each pixel's world width across the beam (3,)."""
    cam = scene.camera
    edges = np.arange(cam.width + 1, dtype=np.float64)
    widths = np.abs(np.diff(_laser_offsets(cam, scene.beams.direction[0], edges)))
    return widths @ image[0]


def laser_exact(scene: Scene, _image: np.ndarray | None = None) -> np.ndarray:
    """sigma_s rho Phi T_beam T_eye / sin(theta) at the centre crossing (3,)."""
    m, b = scene.medium, scene.beams
    d = b.direction[0]
    cos_t = -float(np.array([0.0, 0.0, -1.0]) @ d)
    rho = float(phase_value(("hg", m.g), cos_t))
    sin_t = math.sqrt(1.0 - cos_t * cos_t)
    t_beam = np.exp(-m.sigma_t * 0.5 * float(b.length[0]))
    t_eye = np.exp(-m.sigma_t * LASER_DEPTH)
    return laser_identity(m.sigma_s, rho, b.power[0], t_beam, t_eye, sin_t)


LASER_ANGLES = (90.0, 75.0, 60.0, 45.0, 30.0, 15.0, 5.0, 120.0, 150.0, 175.0)


# ------------------------------------------------------------------ cases

@dataclass(frozen=True)
class Case:
    """A scene, what it stresses, the policy that applies and the bounds it must meet.

    ``exact(scene, interp_image)`` returns the exact answer (an image, or the reduced
    array when ``reduce`` is given); ``reduce(scene, image)`` maps an image to the
    quantity compared (the laser cases compare the weighted row sum).
    """

    name: str
    group: str
    what: str
    policy: str
    build: Callable[[], Scene]
    kernel_tol: float
    exact_label: str = ""
    exact: Callable[[Scene, np.ndarray], np.ndarray] | None = None
    exact_tol: float | None = None
    reduce: Callable[[Scene, np.ndarray], np.ndarray] | None = None
    sample_tol: float | None = None


@dataclass
class Measured:
    """Errors of one case (see the module docstring); None where there is no exact answer."""

    kernel_interp: float
    interp_exact: float | None
    kernel_exact: float | None
    finite: bool
    peak: float
    energy_bias: float | None = None  # sum(interp) / sum(exact) - 1
    sample_exact: float | None = None    # sample_radiance vs the tube integral
    geometry_exact: float | None = None  # the same with sigma_t = 0


def rel_error(a: np.ndarray, ref: np.ndarray) -> float:
    """max |a - ref| / max(max |ref|, 1e-30): 0 when both are all zero."""
    a, ref = np.asarray(a, dtype=np.float64), np.asarray(ref, dtype=np.float64)
    return float(np.max(np.abs(a - ref), initial=0.0) /
                 max(float(np.max(np.abs(ref), initial=0.0)), ERROR_FLOOR))


def render_both(scene: Scene) -> tuple[np.ndarray, np.ndarray]:
    """(kernel image, interpreter image) as float64."""
    return scene.render("opencl"), scene.render("interp")


def measure(case: Case, scene: Scene | None = None) -> Measured:
    """Render ``case`` through both backends and measure its errors."""
    scene = scene if scene is not None else case.build()
    k_img, i_img = render_both(scene)
    finite = bool(np.all(np.isfinite(k_img)) and np.all(np.isfinite(i_img)))
    k, i = k_img, i_img
    if case.reduce is not None:
        k, i = case.reduce(scene, k_img), case.reduce(scene, i_img)
    ie = ke = bias = None
    if case.exact is not None:
        ex = case.exact(scene, i_img)
        ie, ke = rel_error(i, ex), rel_error(k, ex)
        total = float(np.sum(ex))
        bias = float(np.sum(i)) / total - 1.0 if total != 0.0 else 0.0
    se = ge = None
    if case.sample_tol is not None:
        se = rel_error(sample_radiance(scene), ex)
        ge = rel_error(sample_radiance(scene, False), tube_radiance(scene, False))
    return Measured(rel_error(k, i), ie, ke, finite, float(np.max(np.abs(i), initial=0.0)),
                    bias, se, ge)


def _tube(scene: Scene, _img: np.ndarray) -> np.ndarray:
    return tube_radiance(scene)


def _zero(scene: Scene, img: np.ndarray) -> np.ndarray:
    return np.zeros_like(img)


Exact = Callable[[Scene, np.ndarray], np.ndarray]


def _twin(build: Callable[[], Scene], factor: float = 1.0) -> Exact:
    """The exact answer is another scene's interpreter image times ``factor``."""
    def exact(_scene: Scene, _img: np.ndarray) -> np.ndarray:
        return build().render("interp") * factor
    return exact


def _edge_exact(fn: Callable[[np.ndarray], np.ndarray]) -> Exact:
    def exact(_scene: Scene, img: np.ndarray) -> np.ndarray:
        hits, x = img[..., 1], img[..., 2]
        out = np.zeros_like(img)
        out[..., 0] = np.where(hits > 0, fn(x), 0.0) * hits
        out[..., 1], out[..., 2] = hits, x
        return out
    return exact


def _world_tol(offset: float) -> float:
    """Bound for the 'world' shader: ft's factor 1 + 0.5 sin(3 (Px + Py + Pz)) moves by at
    most 0.5 * 3 * 3 ulp(|P|) when each float32 world coordinate is off by one ulp, plus
    the geometry's own float32 error."""
    return 4.5 * float(np.spacing(np.float32(offset * 1.1))) + 2e-4


def _camera_inside(kind: str, kernel: str = "epanechnikov", medium: Medium = HAZE) -> Scene:
    if kind == "radius":      # beam along x, its axis 0.2 from the eye (r = 0.5)
        b = beams_through([[0.0, 0.2, 0.0]], [[1.0, 0.0, 0.0]], 10.0, 0.5, POWER)
    elif kind == "axis":      # the eye on the axis of a beam across the view
        b = beams_through([[0.0, 0.0, 0.0]], [[1.0, 0.0, 0.0]], 10.0, 0.5, POWER)
    elif kind == "start":     # the beam starts at the eye, heading into the view
        b = Beams(start=[[0.0, 0.0, 0.0]], direction=[[0.3, 0.2, -1.0]], length=8.0,
                  radius=0.5, power=POWER)
    elif kind == "start-along":  # starts at the eye along the view direction
        b = Beams(start=[[0.0, 0.0, 0.0]], direction=[[0.0, 0.0, -1.0]], length=8.0,
                  radius=0.5, power=POWER)
    else:                     # radius 1e3: the eye deep inside a huge beam
        b = beams_through([[0.0, 300.0, -200.0]], [[1.0, 0.2, 0.1]], 5000.0, 1000.0, POWER)
        return Scene(b, view(), Medium(sigma_s=1e-3, sigma_a=1e-4), kernel=kernel)
    return Scene(b, view(), medium, kernel=kernel)


def _camera_plane(kind: str) -> Scene:
    if kind == "crossing":    # from 3 behind the eye to 7 in front, 0.8 to the side
        b = Beams(start=[[0.8, 0.0, 3.0]], direction=[[0.0, 0.0, -1.0]], length=10.0,
                  radius=0.3, power=POWER)
    elif kind == "oblique":   # crosses the camera plane obliquely
        b = Beams(start=[[-2.0, 0.3, 4.0]], direction=[[0.4, -0.06, -1.0]], length=11.0,
                  radius=0.3, power=POWER)
    elif kind == "behind-start":
        b = Beams(start=[[1.0, 0.0, 2.0]], direction=[[-0.2, 0.0, -1.0]], length=10.0,
                  radius=0.3, power=POWER)
    else:                     # wholly behind the eye
        b = Beams(start=[[-1.0, 0.0, 1.0]], direction=[[0.4, 0.1, 1.0]], length=5.0,
                  radius=0.3, power=POWER)
    return Scene(b, view(fov=90.0), FOG)


def _length(kind: str) -> Scene:
    if kind == "zero":        # vertical, camera in its plane: cos = 0 rays sit in it
        b = Beams(start=[[0.0, 0.0, -5.0]], direction=[[0.0, 1.0, 0.0]], length=0.0,
                  radius=0.5, power=POWER)
    elif kind == "1e-6-edge":  # the centre row lies exactly in the start plane
        b = Beams(start=[[0.0, 0.0, -5.0]], direction=[[0.0, 1.0, 0.0]], length=1e-6,
                  radius=0.5, power=POWER)
    elif kind == "1e-6":
        b = Beams(start=[[0.0, 0.0, -5.0]], direction=[[0.0, 1.0, 0.3]], length=1e-6,
                  radius=0.5, power=POWER)
    elif kind == "1e6-start":  # seen up to 5 from its start (just outside the view)
        b = Beams(start=[[-3.0, 0.1, -5.0]], direction=[[1.0, 0.0, -0.05]], length=1e6,
                  radius=0.5, power=POWER)
    else:                     # seen near its middle; v ~ 5e5 needs sigma_t v moderate
        b = Beams(start=[[-5e5, 0.1, -5.0]], direction=[[1.0, 0.0, 0.0]], length=1e6,
                  radius=0.5, power=POWER)
        return Scene(b, view(), Medium(sigma_s=1e-6, sigma_a=1e-7))
    return Scene(b, view(), FOG)


def _sigma(sigma_s: float, sigma_a: float, s: float = 1.0) -> Scene:
    return replace(long_scene(s=s), medium=Medium(sigma_s=sigma_s, sigma_a=sigma_a))


def _power(p: float) -> Scene:
    sc = base_scene()
    b = sc.beams
    return replace(sc, beams=Beams(start=b.start, direction=b.direction, length=b.length,
                                   radius=b.radius, power=b.power * p))


def _directions(kind: str) -> Scene:
    sc = base_scene()
    b = sc.beams
    scale = {"unnormalised": np.array([[3.0], [0.01], [250.0]]),
             "huge": np.array([[1e200], [1e150], [1e300]]),
             "tiny": np.array([[1e-200], [1e-300], [1e-310]])}[kind]
    return replace(sc, beams=Beams(start=b.start, direction=b.direction * scale,
                                   length=b.length, radius=b.radius, power=b.power))


def _edges_scene(which: int) -> Scene:
    b = beams_through([[0.0, 0.0, -4.0]], [[1.0, 0.2, 0.1]], 6.0, 0.8)
    return Scene(b, view(16, 16), FOG, shader="edges", params={"which": which})


def _world(offset: float) -> Scene:
    return offset_scene(base_scene(shader="world"), [offset, -0.5 * offset, 0.25 * offset])


WINDOW = "clipped tube chord: its exact integral / k(u*), z at its density's centroid"
MOMENTS = ("eye transmittance matched to the chord density's mean and variance "
           "(the skewness term remains)")
POINT = "Equation 3's transmittance at t* over the whole chord"
EQ3 = "Equation 3 (tube chord inside the beam)"
FRONT = "only the chord in front of the eye counts"
TUBE = "tube integral"
TWIN = "base scene"


def _vertical() -> Scene:
    b = beams_through([[-0.3, 0.0, -4.0], [0.0, 0.0, -5.0], [0.4, 0.0, -6.0]], [[0, 1, 0]] * 3,
                      20.0, [0.2, 0.3, 0.25], [[1, 0.7, 0.4], [0.5, 1, 0.2], [0.3, 0.3, 1]])
    return Scene(b, view(), FOG)


def _depth_scene() -> Scene:
    return replace(base_scene(), camera=view(16, 16, 50.0, depth=np.full((16, 16), 4.0)))


def _tube_case(name: str, group: str, what: str, policy: str, build: Callable[[], Scene],
               exact_tol: float, sample_tol: float, kernel_tol: float = 2e-5) -> Case:
    return Case(name, group, what, policy, build, kernel_tol, TUBE, _tube, exact_tol,
                sample_tol=sample_tol)


def _twin_case(name: str, group: str, what: str, policy: str, build: Callable[[], Scene],
               label: str = TWIN, factor: float = 1.0, exact_tol: float = 1e-9,
               twin: Callable[[], Scene] = base_scene) -> Case:
    return Case(name, group, what, policy, build, 2e-5, label, _twin(twin, factor), exact_tol)


def _zero_case(name: str, group: str, what: str, policy: str, build: Callable[[], Scene]) -> Case:
    return Case(name, group, what, policy, build, 0.0, "zero", _zero, 0.0)


# exact_tol: the measured bias (interpreter vs exact, peak-relative) with a 25% margin;
# sample_tol: the same for sample_radiance (the float64 sample assembled in Python).
CASES: tuple[Case, ...] = (
    _tube_case("parallel", "theta -> 0", "beam along the centre ray, 0.3 r from it", WINDOW,
               lambda: near_parallel(0.0), 4.6e-05, 4.6e-05),
    _tube_case("parallel-box", "theta -> 0", "as parallel, box kernel", WINDOW,
               lambda: near_parallel(0.0, kernel="box"), 0.00021, 0.00021),
    _tube_case("parallel-on-axis", "theta -> 0", "centre ray on the beam axis", WINDOW,
               lambda: near_parallel(0.0, offset=0.0), 5.7e-05, 5.7e-05),
    _tube_case("anti-parallel", "theta -> 0", "beam towards the eye along the centre ray",
               WINDOW, lambda: near_parallel(0.0, backwards=True), 1e-09, 1e-09),
    _tube_case("tilt-1e-7", "theta -> 0", "parallel tilted by 1e-7 rad", WINDOW,
               lambda: near_parallel(1e-7), 4.6e-05, 4.6e-05),
    _tube_case("anti-tilt-1e-7", "theta -> 0", "anti-parallel tilted by 1e-7 rad", WINDOW,
               lambda: near_parallel(1e-7, backwards=True), 1e-09, 1e-09),
    _tube_case("tilt-1e-3", "theta -> 0", "parallel tilted by 1e-3 rad", WINDOW,
               lambda: near_parallel(1e-3), 4.8e-05, 4.8e-05),
    _tube_case("parallel-dense", "theta -> 0", "as parallel in fog (sigma_t ~ 0.3)",
               f"{WINDOW}; {MOMENTS}", lambda: near_parallel(0.0, medium=FOG_HG), 0.093,
               0.093),
    _tube_case("vertical-90", "theta = 90", "vertical beams, level camera: centre row cos = 0",
               EQ3, _vertical, 0.0006, 0.0006),
    _tube_case("inside-radius", "camera in beam", "eye 0.4 r from the axis", FRONT,
               lambda: _camera_inside("radius"), 1.5e-09, 1.5e-09),
    _tube_case("on-axis", "camera in beam", "eye on the axis, beam across the view", FRONT,
               lambda: _camera_inside("axis"), 1.4e-09, 1.4e-09),
    _tube_case("at-start", "camera in beam", "beam starts at the eye", FRONT,
               lambda: _camera_inside("start"), 3.3e-05, 3.3e-05),
    _tube_case("at-start-box", "camera in beam", "beam starts at the eye, box kernel", FRONT,
               lambda: _camera_inside("start", "box"), 0.00011, 0.00011),
    _tube_case("at-start-dense", "camera in beam", "beam starts at the eye, in fog",
               f"{FRONT}; {MOMENTS}", lambda: _camera_inside("start", medium=FOG), 0.067,
               0.067),
    _tube_case("at-start-along", "camera in beam", "starts at the eye along the view", FRONT,
               lambda: _camera_inside("start-along"), 3.3e-05, 3.3e-05),
    _tube_case("radius-1e3-inside", "camera in beam", "radius 1e3 around the eye", FRONT,
               lambda: _camera_inside("huge"), 0.0027, 0.0027),
    _tube_case("crossing-plane", "camera plane", "from 3 behind to 7 in front, beside the eye",
               f"{FRONT}; {POINT}", lambda: _camera_plane("crossing"), 0.068, 0.068),
    _tube_case("crossing-oblique", "camera plane", "crosses the camera plane obliquely",
               f"{FRONT}; {POINT}", lambda: _camera_plane("oblique"), 0.19, 0.19),
    _tube_case("starts-behind", "camera plane", "starts 2 behind the eye",
               f"{FRONT}; {POINT}", lambda: _camera_plane("behind-start"), 0.12, 0.12),
    _zero_case("wholly-behind", "camera plane", "every point behind the eye", FRONT,
               lambda: _camera_plane("behind")),
    _zero_case("length-0", "length", "zero length, eye in its plane (cos = 0 rays)",
               "a zero-length segment has no extent", lambda: _length("zero")),
    _tube_case("length-1e-6-edge-on", "length", "1e-6 long, centre row in its start plane",
               "closed extent 0 <= s <= L", lambda: _length("1e-6-edge"), 0.004, 0.004),
    _tube_case("length-1e-6", "length", "1e-6 long, seen obliquely",
               f"{WINDOW}; interval = L / abs(cos)", lambda: _length("1e-6"), 1e-09, 1e-09),
    _tube_case("length-1e6-start", "length", "1e6 long, seen up to 5 from its start",
               f"{EQ3}; {POINT}", lambda: _length("1e6-start"), 0.0027, 0.0027),
    _tube_case("length-1e6-middle", "length", "1e6 long, seen 5e5 along it", EQ3,
               lambda: _length("1e6-middle"), 1e-09, 1e-09),
    _twin_case("radius-1e-6", "radius", "base scene scaled by 10^-5.5 (r ~ 1e-6)",
               "scale invariance: image x s^-2", lambda: scaled(base_scene(), 10 ** -5.5),
               "base scene / s^2", 10 ** 11.0),
    _twin_case("radius-1e3", "radius", "base scene scaled by 2e3 (r ~ 1e3)",
               "scale invariance: image x s^-2", lambda: scaled(base_scene(), 2e3),
               "base scene / s^2", 1 / 4e6),
    _twin_case("offset-1e4", "offset", "base scene moved by (1, -0.5, 0.25) 1e4",
               "camera-relative float64 subtraction",
               lambda: offset_scene(base_scene(), [1e4, -5e3, 2.5e3])),
    _twin_case("offset-1e6", "offset", "base scene moved by (1, -0.5, 0.25) 1e6",
               "camera-relative float64 subtraction",
               lambda: offset_scene(base_scene(), [1e6, -5e5, 2.5e5])),
    Case("world-P-1e4", "offset", "shader reads world P, scene moved 1e4",
         "P is float32 world space: ulp(abs(P)) error", lambda: _world(1e4), _world_tol(1e4)),
    Case("world-P-1e6", "offset", "shader reads world P, scene moved 1e6",
         "P is float32 world space: ulp(abs(P)) error", lambda: _world(1e6), _world_tol(1e6)),
    _zero_case("sigma-0", "sigma_t", "sigma_s = sigma_a = 0", "Equation 3",
               lambda: _sigma(0.0, 0.0)),
    _tube_case("sigma-1e-6", "sigma_t", "sigma_t = 1e-6, long beams", EQ3,
               lambda: _sigma(1e-6, 0.0), 1e-09, 1e-09),
    _tube_case("sigma-1", "sigma_t", "sigma_t = 1, long beams", f"{EQ3}; {POINT}",
               lambda: _sigma(0.5, 0.5), 0.0034, 0.0034),
    _tube_case("sigma-1e2-near", "sigma_t", "sigma_t = 100, long beams scaled by 5e-3",
               f"{EQ3}; {POINT}", lambda: _sigma(60.0, 40.0, 5e-3), 0.0017, 0.0017),
    _tube_case("sigma-1e4-near", "sigma_t", "sigma_t = 1e4, long beams scaled by 5e-5",
               f"{EQ3}; {POINT}", lambda: _sigma(6e3, 4e3, 5e-5), 0.0017, 0.0017),
    _zero_case("sigma-1e4", "sigma_t", "sigma_t = 1e4 at z ~ 4: exp underflows in both",
               "exp(-x) underflows to exactly 0", lambda: _sigma(6e3, 4e3)),
    _zero_case("power-0", "power", "every power 0", "Equation 3", lambda: _power(0.0)),
    _twin_case("power-1e30", "power", "every power 1e30", "Equation 3 (linear in power)",
               lambda: _power(1e30), "base scene x 1e30", 1e30, 1e-12),
    Case("pixel-1e6-beams", "accumulation", "1e6 beams over one pixel",
         f"{ACC_BLOCK}-beam float32 partial sums", many_beams, accumulation_bound(10 ** 6)),
    _twin_case("direction-unnormalised", "directions", "directions scaled by 3, 0.01, 250",
               "the host normalises in float64", lambda: _directions("unnormalised")),
    _twin_case("direction-huge", "directions", "components 1e150 .. 1e300",
               "normalised after scaling by the largest component",
               lambda: _directions("huge")),
    _twin_case("direction-tiny", "directions", "components 1e-310 .. 1e-200 (denormal)",
               "normalised after scaling by the largest component",
               lambda: _directions("tiny")),
    _tube_case("depth-inside-beam", "ray end", "a depth image ends rays inside beams",
               f"the ray extent [0, tmax] clips the chord; {WINDOW}", _depth_scene, 0.00014,
               0.00014),
) + tuple(
    Case(f"laser-{kernel[:3]}-{theta:g}", "laser in fog", f"{kernel}, theta = {theta:g} deg",
         "sum across the beam = sigma_s rho Phi T_b T_e / sin(theta)",
         (lambda th=theta, k=kernel: laser_scene(th, k)), 2e-5, "identity", laser_exact, 1e-5,
         laser_sum)
    for kernel in ("box", "epanechnikov") for theta in LASER_ANGLES
) + tuple(
    Case(f"math-{i}", "shader math", f"`{expr}`", "defined value (beamsl/lang/semantics.py)",
         (lambda i=i: _edges_scene(i)), 2e-6, "defined value", _edge_exact(fn), 1e-12)
    for i, (expr, fn) in enumerate(EDGE_MATH)
)

CASE_BY_NAME = {c.name: c for c in CASES}


# ------------------------------------------------------------------ the 1/sin(theta) policy

BIAS_ANGLES = (math.pi / 2, 0.3, 0.1, 0.03, 0.02, 0.01, 5e-3, 2e-3, 1e-3, 1e-4, 1e-5, 1e-7, 0.0)
BIAS_RADIUS, BIAS_LENGTH, BIAS_Q, BIAS_DEPTH = 0.1, 10.0, 0.3, 10.0
BIAS_MEDIUM = Medium(sigma_s=1e-3, sigma_a=0.0)


def bias_scene(angle: float, kernel: str) -> Scene:
    """A 1x1 image whose ray passes a beam's middle at BIAS_Q r, at ``angle`` rad to it."""
    d = _rot([0.0, 0.0, -1.0], [0.0, 1.0, 0.0], angle)
    b = beams_through([[0.0, BIAS_Q * BIAS_RADIUS, -BIAS_DEPTH]], [d], BIAS_LENGTH,
                      BIAS_RADIUS, [[1.0, 1.0, 1.0]])
    return Scene(b, view(1, 1, 10.0), BIAS_MEDIUM, kernel=kernel)


def previous_plateau(kernel: str, q: float = BIAS_Q) -> float:
    """What the former chord / (2r) policy gave over the tube integral for a ray parallel to
    a beam at q r from its axis, no extinction: k(q r) L / (2 r) over f(q r) L."""
    return (math.pi / 2 if kernel == "box" else math.pi / 4) * math.sqrt(1.0 - q * q)


@dataclass
class BiasRow:
    angle: float
    inv_sin: float             # 1 / sin(theta)
    inv_sin_epa: float         # inv_sin_theta of docs/geometry.md, Epanechnikov tube
    inv_sin_box: float         # the same, box tube
    eq3_over_exact: float      # unbounded Equation 3 / tube (Epanechnikov render)
    render_over_exact: float   # Epanechnikov render (interpreter) / tube
    epa_over_exact: float      # sample_radiance / tube, Epanechnikov
    box_over_exact: float      # sample_radiance / tube, box
    kernel_vs_interp: float    # max over both kernels of |kernel / interp - 1|


def bias_row(angle: float) -> BiasRow:
    """One row of the 1/sin(theta) table (renders a 1x1 image per kernel and backend)."""
    ratios: dict[str, float] = {}
    inv: dict[str, float] = {}
    kvi, render_ratio = 0.0, 0.0
    for kernel in ("box", "epanechnikov"):
        sc = bias_scene(angle, kernel)
        b = sc.beams
        inv[kernel] = float(beam_samples(np.array([0.0, 0.0, -1.0]), np.inf, b.start[0],
                                         b.direction[0], b.length[0], b.radius[0],
                                         kernel=kernel)["inv_sin_theta"])
        k_img, i_img = render_both(sc)
        exact = float(tube_radiance(sc)[0, 0, 0])
        ratios[kernel] = float(sample_radiance(sc)[0, 0, 0]) / exact
        if kernel == "epanechnikov":
            render_ratio = float(i_img[0, 0, 0]) / exact
        kvi = max(kvi, abs(float(k_img[0, 0, 0] / i_img[0, 0, 0]) - 1.0))
    sin_t = math.sin(angle)
    # Equation 3 uses 1/sin where the sample uses its chord integral, all else equal
    eq3 = math.inf if sin_t == 0.0 else render_ratio / (inv["epanechnikov"] * sin_t)
    return BiasRow(angle, math.inf if sin_t == 0.0 else 1.0 / sin_t, inv["epanechnikov"],
                   inv["box"], eq3, render_ratio, ratios["epanechnikov"], ratios["box"], kvi)


# ------------------------------------------------------------------ random configurations

RANDOM_KERNEL_TOL = 2e-4  # kernel vs interpreter, relative to the image peak (Epanechnikov)


def random_scene(p: Mapping[str, Any]) -> Scene:
    """A scene from drawn parameters: ``beams`` (list of dicts with mid, dir, length,
    radius, power), ``eye`` (camera position), ``look`` (direction), ``fov``,
    ``sigma_s``, ``sigma_a``, ``phase``, ``g``."""
    bs = p["beams"]
    b = beams_through([x["mid"] for x in bs], [x["dir"] for x in bs],
                      [x["length"] for x in bs], [x["radius"] for x in bs],
                      [x["power"] for x in bs])
    cam = view(16, 16, p["fov"], p["eye"], p["look"])
    return Scene(b, cam, Medium(p["sigma_s"], p["sigma_a"], p["phase"], p["g"]))


def random_params(rng: np.random.Generator) -> dict[str, Any]:
    """Parameters for ``random_scene`` (the hypothesis test draws the same structure)."""
    def direction() -> list[float]:
        while True:
            d = rng.uniform(-1.0, 1.0, 3)
            if np.linalg.norm(d) > 0.1:
                return d.tolist()
    beams = [{"mid": [rng.uniform(-2, 2), rng.uniform(-2, 2), rng.uniform(-8, 1)],
              "dir": direction(), "length": rng.uniform(0.0, 10.0),
              "radius": rng.uniform(0.05, 1.0), "power": rng.uniform(0.0, 2.0, 3).tolist()}
             for _ in range(int(rng.integers(1, 5)))]
    look = direction()
    look[2] = -abs(look[2]) - 0.2
    return {"beams": beams, "eye": rng.uniform(-1, 1, 3).tolist(), "look": look,
            "fov": rng.uniform(20.0, 100.0), "sigma_s": rng.uniform(0.0, 1.0, 3).tolist(),
            "sigma_a": rng.uniform(0.0, 0.5, 3).tolist(),
            "phase": str(rng.choice(["isotropic", "hg", "schlick", "rayleigh"])),
            "g": rng.uniform(-0.8, 0.8)}


# ------------------------------------------------------------------ rejected input

SHADER_SOURCES["gained"] = """shader gained(float gain = 1.0, color tint = color(1.0))
{
    ft = power * beam_kernel(u, radius) * gain * tint;
}"""


def _render_with(beams: Beams | None = None, camera: Camera | None = None,
                 medium: Medium | None = None, params: dict[str, Any] | None = None) -> None:
    beamsl.render(shader("gained"), beams if beams is not None else _beams(),
                  camera if camera is not None else view(8, 8), medium or FOG, params)


def _beams(key: str | None = None, index: int = 0, value: Any = None) -> Beams:
    data: dict[str, Any] = {"start": [[0.0, 0.0, -5.0]] * 3, "direction": [[1.0, 0.0, 0.0]] * 3,
                            "length": [1.0] * 3, "radius": [0.5] * 3, "power": [[1.0] * 3] * 3}
    attrs = {"density": np.ones(3)}
    if key == "attr":
        attrs["density"][index] = value
    elif key is not None:
        arr = np.array(data[key], dtype=np.float64)
        arr[index] = value
        data[key] = arr
    return Beams(**data, attributes=attrs)


def _curves(key: str, vertex: int, value: Any) -> Beams:
    verts = np.array([[0, 0, -5], [1, 0, -5], [0, 1, -5], [1, 1, -5], [2, 1, -5]], dtype=float)
    radius = np.full(5, 0.3)
    {"curve_vertices": verts, "curve_radius": radius}[key][vertex] = value
    return Beams(curves=beamsl.renderer.beams.CurvedBeams(verts, [0, 2, 5], radius))


@dataclass(frozen=True)
class Rejection:
    """Bad input that must raise BeamslError matching ``message`` (field and index)
    before any kernel is built."""

    name: str
    what: str
    make: Callable[[], Any]
    message: str


NAN, INF = float("nan"), float("inf")


def _cam(**kw: Any) -> Callable[[], None]:
    return lambda: _render_with(camera=Camera(**kw))


def _bad_beam(key: str, index: int, value: Any) -> Callable[[], None]:
    return lambda: _render_with(_beams(key, index, value))


def _depth_with_nan() -> np.ndarray:
    depth = np.full((4, 8), 5.0)
    depth[1, 3] = NAN
    return depth


REJECTIONS: tuple[Rejection, ...] = (
    Rejection("beam-start-nan", "NaN in beam 2's start", _bad_beam("start", 2, [0, NAN, 0]),
              r"beam 2: 'start' is not finite \(nan\)"),
    Rejection("beam-direction-inf", "Inf in beam 1's direction",
              _bad_beam("direction", 1, [INF, 0, 0]), r"beam 1: 'direction' is not finite \(inf\)"),
    Rejection("beam-direction-zero", "beam 1's direction is (0, 0, 0)",
              _bad_beam("direction", 1, [0, 0, 0]), r"beam 1: 'direction' has zero length"),
    Rejection("beam-length-inf", "beam 0's length is -Inf", _bad_beam("length", 0, -INF),
              r"beam 0: 'length' is not finite \(-inf\)"),
    Rejection("beam-radius-nan", "beam 2's radius is NaN", _bad_beam("radius", 2, NAN),
              r"beam 2: 'radius' is not finite \(nan\)"),
    Rejection("beam-power-inf", "Inf in beam 1's power", _bad_beam("power", 1, [1, INF, 1]),
              r"beam 1: 'power' is not finite \(inf\)"),
    Rejection("beam-attr-nan", "beam 2's attribute 'density' is NaN", _bad_beam("attr", 2, NAN),
              r"beam 2: 'attr_density' is not finite"),
    Rejection("beam-power-1e39", "beam 1's power 1e39 (Inf in float32)",
              _bad_beam("power", 1, [1e39, 1, 1]), r"beam 1: 'power' is outside the float32 range"),
    Rejection("beam-radius-1e-40", "beam 0's radius 1e-40 (a float32 denormal)",
              _bad_beam("radius", 0, 1e-40), r"beam 0: 'radius' is below the float32 normal range"),
    Rejection("curve-vertex-nan", "NaN in curve 1's vertex 4",
              lambda: _render_with(_curves("curve_vertices", 4, [NAN, 0, 0])),
              r"curve 1 vertex 4: 'curve_vertices' is not finite"),
    Rejection("curve-radius-inf", "Inf radius at curve 0's vertex 1",
              lambda: _render_with(_curves("curve_radius", 1, INF)),
              r"curve 0 vertex 1: 'curve_radius' is not finite"),
    Rejection("camera-position-nan", "NaN in the camera position", _cam(position=(0, NAN, 0)),
              r"camera: 'position' is not finite"),
    Rejection("camera-look-at-inf", "Inf in look_at", _cam(look_at=(0, 0, -INF)),
              r"camera: 'look_at' is not finite"),
    Rejection("camera-up-nan", "NaN in up", _cam(up=(NAN, 1, 0)), r"camera: 'up' is not finite"),
    Rejection("camera-fov-nan", "fov NaN", _cam(fov=NAN),
              r"camera: 'fov' must be between 0 and 180"),
    Rejection("camera-matrix-inf", "Inf in the camera matrix",
              _cam(matrix=np.diag([1.0, 1.0, 1.0, INF])), r"camera: 'matrix' is not finite"),
    Rejection("camera-depth-nan", "NaN in the depth image at (3, 1)",
              lambda: _render_with(camera=Camera(width=8, height=4, depth=_depth_with_nan())),
              r"camera: 'depth' at pixel \(x=3, y=1\) must be finite"),
    Rejection("camera-position-1e39", "camera position 1e39 (Inf in float32)",
              _cam(position=(1e39, 0, 0), look_at=(1e39, 0, -1)),
              r"camera: 'position' is outside the float32 range"),
    Rejection("medium-sigma-s-nan", "NaN in sigma_s",
              lambda: _render_with(medium=Medium(sigma_s=[0.1, NAN, 0.1])),
              r"'sigma_s' is not finite"),
    Rejection("medium-sigma-a-inf", "Inf in sigma_a",
              lambda: _render_with(medium=Medium(sigma_a=INF)), r"'sigma_a' is not finite"),
    Rejection("medium-g-nan", "phase g NaN",
              lambda: _render_with(medium=Medium(phase="hg", g=NAN)),
              r"phase asymmetry g must be in \(-1, 1\)"),
    Rejection("param-float-nan", "shader parameter gain = NaN",
              lambda: _render_with(params={"gain": NAN}), r"parameter 'gain' is not finite"),
    Rejection("param-color-inf", "shader parameter tint = (1, Inf, 1)",
              lambda: _render_with(params={"tint": [1.0, INF, 1.0]}),
              r"parameter 'tint' is not finite"),
    Rejection("param-float-1e39", "shader parameter gain = 1e39 (Inf in float32)",
              lambda: _render_with(params={"gain": 1e39}),
              r"parameter 'gain' is outside the float32 range"),
    Rejection("medium-sigma-s-1e39", "sigma_s = 1e39 (Inf in float32)",
              lambda: _render_with(medium=Medium(sigma_s=1e39)),
              r"'sigma_s' is outside the float32 range"),
    Rejection("options-time-nan", "render option time = NaN", lambda: RenderOptions(time=NAN),
              r"'time' must be a finite number"),
    Rejection("beams-changed-in-place", "beam 1's start set to NaN after construction",
              lambda: _render_with(_changed_beams()), r"beam 1: 'start' is not finite"),
    Rejection("camera-changed-in-place", "camera position set to NaN after construction",
              lambda: _render_with(camera=_changed_camera()), r"camera: 'position' is not finite"),
)


def _changed_beams() -> Beams:
    b = _beams()
    b.start[1, 2] = NAN
    return b


def _changed_camera() -> Camera:
    cam = view(8, 8)
    cam.position = np.array([NAN, 0.0, 0.0])
    return cam
