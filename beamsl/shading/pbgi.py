"""Point-based global illumination from photon beams (paper Section 8.1, after Christensen
2008): the light the beams scatter out of the medium lands on surfaces (docs/pbgi.md).

Every beam (straight, or each segment of a curved one) is point-sampled along its length;
each sample is a point light of power P = sigma_s * integral of Phi over its interval of
the beam, with the beam's direction of travel b.  Its radiant intensity towards the unit
direction w is I(w) = P rho(b . w) (rho the medium's phase function, normalised over the
sphere), and the irradiance it gives a surface point x with normal n is

    E = I(w) max(0, n . -w) / d^2 * T(y, x) [* V(y, x)],     w = (x - y) / d, d = |x - y|.

``indirect_irradiance`` sums these with a cluster tree (a k-d tree over the points with
each node's power, power-weighted centroid, box, mean direction and a low-order
spherical-harmonic correction of its angular shape): a node whose box diagonal over its
distance to the receiver is below ``theta`` (Barnes-Hut), and whose directions are
coherent enough for the phase function, is one light; leaves of up to ``leaf_size``
points are summed exactly.  ``brute_force_irradiance`` is
the exact sum, the reference.  Surface radiance is albedo / pi * E
(``indirect_radiance``).
"""
from __future__ import annotations

import functools
import math
import os
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from ..base.diagnostics import BeamslError
from ..base.inputs import UNCONFINED, FileAccess
from ..compiler.shader import Shader, compile
from ..generation.occluders import Occluders
from ..lang.interp import Interpreter
from ..renderer.beams import Beams
from ..renderer.culling import phase_max
from ..renderer.medium import Medium
from ..lang.shader_kinds import PHASE_MODELS

WHERE = "pbgi"
MAX_POINTS = 20_000_000      # samples one call may make (each is 9 float64s and more)
PAIRS = 1 << 19              # (receiver, light) pairs evaluated at once: bounds temporaries
POINTS_PER_RUN = 1 << 18       # beam samples one interpreter run shades
SH_PAIRS = 1 << 16           # of which with spherical harmonics (72 coefficients each)
INV_4PI = 1.0 / (4.0 * math.pi)


# ------------------------------------------------------------------ phase function

# the stdlib's phase(cos theta) is its one definition; the interpreter evaluates it here
_PHASE_PROBE = "beamlight phase_probe() { emit = color(phase(v)); }"


@functools.lru_cache(maxsize=1)
def _phase_probe() -> Shader:
    return compile(_PHASE_PROBE, filename="<phase>")


def phase_function(medium: Medium, cos_t: np.ndarray) -> np.ndarray:
    """The medium's phase function rho(cos theta), normalised over the sphere: the stdlib's
    ``phase`` (stdlib/phase.bsl: HG with g, Schlick with k = g, Rayleigh, isotropic) run by
    the float64 interpreter; theta is the angle between the direction of travel and the
    scattered direction."""
    c = np.asarray(cos_t, dtype=np.float64)
    flat = c.reshape(-1)
    if not flat.size:
        return np.zeros(c.shape)
    from ..renderer.bind import RenderOptions, scene_globals
    shader = _phase_probe()
    out = Interpreter(shader.program, {}, {}).run(
        {**scene_globals(medium, RenderOptions()), "v": flat}, flat.size)["emit"]
    return np.broadcast_to(out[0], flat.shape).reshape(c.shape)


# ------------------------------------------------------------------ sampling the beams

@dataclass(eq=False)
class BeamPoints:
    """Point lights sampled from beams: ``position`` (n, 3) world space, ``direction``
    (n, 3) the unit direction of travel of the beam there, ``power`` (n, 3) RGB watts
    scattered out of the beam over the sample's interval (sigma_s * integral of Phi)."""

    position: np.ndarray
    direction: np.ndarray
    power: np.ndarray

    def __len__(self) -> int:
        return len(self.position)

    @property
    def total_power(self) -> np.ndarray:
        """(3,) the summed power of all samples."""
        return self.power.sum(axis=0)


def _positive(value: Any, name: str) -> float:
    ok = isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(
        value, (bool, np.bool_))
    x = float(value) if ok else math.nan
    if not (math.isfinite(x) and x > 0.0):
        raise BeamslError(f"'{name}' must be a finite number > 0, got {value!r}", WHERE)
    return x


PHYSICAL_BEAMLIGHT = "beamlight physical() { }"


@functools.lru_cache(maxsize=1)
def physical_beamlight() -> Shader:
    """The beamlight shader that defines nothing: every sample sends its physical power."""
    return compile(PHYSICAL_BEAMLIGHT, filename="<physical beamlight>")


def check_beamlight(shader: Shader, where: str) -> None:
    """Refuse a shader of another kind where a beamlight shader belongs."""
    kind = shader.result.kind
    if kind.runner != "points":
        span = shader.decl.span
        raise BeamslError(f"'{shader.name}' is a {kind.name}, which {kind.role}: lighting "
                          "surfaces from beams takes 'beamlight NAME(...) { emit = ...; }'",
                          where or f"{span.file}:{span.line}:{span.col}")


def beam_samples(beams: Beams, medium: Medium, spacing: float, seed: int = 0, *,
                 jitter: bool = False, max_points: int = MAX_POINTS,
                 shader: Shader | None = None, params: Mapping[str, Any] | None = None,
                 textures: Mapping[str, Any] | None = None, time: float = 0.0,
                 frame: float = 0.0, access: FileAccess = UNCONFINED,
                 base_dir: str | os.PathLike[str] | None = None) -> BeamPoints:
    """Point-sample every straight beam and curve segment of ``beams`` every ``spacing``
    of length (stratified: each segment is cut into ceil(length / spacing) equal
    intervals, one point each, at the interval's midpoint, or with ``jitter`` drawn from
    the interval in proportion to the light scattered there, from ``seed``).

    A point's power is the ``emit`` output of the beamlight ``shader`` (with ``params``,
    ``textures``, ``time`` and ``frame``), run in the float64 interpreter once per point;
    its default (stdlib/beamlight.bsl, and no shader) is sigma_s times the exact integral
    of Phi(v) = power exp(-sigma_t v) over the point's interval, v the arc length from the
    beam's start (curves: ``v0`` of the segment plus the distance along it; the segment's
    power is the mean of its two vertices', as the renderer uses it), so the samples'
    total is the beam's scattered power sigma_s power (1 - exp(-sigma_t L)) / sigma_t
    whatever the spacing.  Beam radii are ignored: the points lie on the axis."""
    h = _positive(spacing, "spacing")
    shader = shader if shader is not None else physical_beamlight()
    check_beamlight(shader, "")
    seg = beams.segments(np.zeros(3), dtype=np.float64)
    length = seg.length.astype(np.float64)
    with np.errstate(over="ignore", invalid="ignore"):
        count_f = np.ceil(length / h)
    total = float(count_f.sum()) if len(length) else 0.0
    if not math.isfinite(total) or total > max_points:
        raise BeamslError(f"spacing {h:g} gives {total:.3g} samples, more than the limit "
                          f"{max_points}: use a larger spacing", WHERE)
    count = count_f.astype(np.int64)
    n = int(count.sum())
    idx = np.repeat(np.arange(len(length)), count)  # segment of each sample
    first = np.concatenate([[0], np.cumsum(count)[:-1]]) if len(count) else count
    k = np.arange(n) - np.repeat(first, count)        # interval index within the segment
    dv = (length / np.maximum(count, 1))[idx]         # interval length
    a = k * dv                                        # interval start along the segment
    if jitter:
        u = np.random.default_rng(seed).random(n)
        # t in [0, dv) with density proportional to exp(-s t), s the channels' mean
        sm = float(np.mean(medium.sigma_t))
        x = sm * dv
        with np.errstate(divide="ignore", invalid="ignore"):
            t = np.where(x > 1e-12, -np.log1p(u * np.expm1(-x)) / (sm if sm > 0 else 1.0),
                         u * dv)
        t = np.clip(t, 0.0, dv)
    else:
        t = 0.5 * dv
    pos = seg.start[idx] + (a + t)[:, None] * seg.direction[idx]
    power = _emit(shader, seg, idx, pos, seg.v0.astype(np.float64)[idx] + a, dv, medium,
                  params, textures, time, frame, access, base_dir)
    return BeamPoints(pos, seg.direction[idx].copy(), power)


def _emit(shader: Shader, seg: Any, idx: np.ndarray, pos: np.ndarray, v: np.ndarray,
          dv: np.ndarray, medium: Medium, params: Mapping[str, Any] | None,
          textures: Mapping[str, Any] | None, time: float, frame: float,
          access: FileAccess, base_dir: str | os.PathLike[str] | None) -> np.ndarray:
    """(n, 3) the beamlight shader's ``emit`` at the samples (finite, >= 0)."""
    from ..renderer.bind import RenderOptions, bind, segment_attributes
    options = RenderOptions(time=time, frame=frame)
    binding = bind(shader, medium, params, textures, options, access=access,
                   base_dir=base_dir, render_kind=False)
    if not len(idx):
        return np.zeros((0, 3))
    per: dict[str, np.ndarray] = dict(
        P=pos.T, v=v, dv=dv, beamID=seg.beam_id[idx].astype(np.int64), power=seg.power[idx].T,
        radius=seg.radius[idx], length=seg.total_length[idx], beam_dir=seg.direction[idx].T,
        beam_start=seg.beam_start[idx].T)
    for name, a in segment_attributes(shader, seg).items():
        per[name] = a[idx].T if a.ndim == 2 else a[idx]
    interp = Interpreter(shader.program, binding.values, binding.textures)
    out = np.empty((len(idx), 3))
    for i0 in range(0, len(idx), POINTS_PER_RUN):
        i1 = min(len(idx), i0 + POINTS_PER_RUN)
        env = {**binding.scene, **{k: a[..., i0:i1] for k, a in per.items()}}
        out[i0:i1] = np.broadcast_to(interp.run(env, i1 - i0)["emit"].T, (i1 - i0, 3))
    bad = ~np.isfinite(out) | (out < 0.0)
    if bad.any():
        i = int(np.flatnonzero(bad.any(axis=1))[0])
        raise BeamslError(f"beamlight '{shader.name}': emit is {out[i].tolist()} at the "
                          f"sample {i} of beam {int(seg.beam_id[idx[i]])} (v = {v[i]:g}); "
                          "it must be finite and >= 0", shader.program.main_file)
    return out


# ------------------------------------------------------------------ spherical harmonics

def _sh_rows(x: np.ndarray, y: np.ndarray, z: np.ndarray, order: int,
             first: int = 0) -> np.ndarray:
    """((order + 1)^2 - first^2, k) the real orthonormal spherical harmonics of the unit
    vectors (x, y, z) (each (k,)), row l^2 + l + m - first^2 for l = first..order."""
    k = len(x)
    out = np.empty(((order + 1) ** 2 - first * first, k))
    off = first * first
    cos_m = [np.ones(k)]   # Re (x + iy)^m
    sin_m = [np.zeros(k)]  # Im (x + iy)^m
    for m in range(order):
        cos_m.append(cos_m[m] * x - sin_m[m] * y)
        sin_m.append(sin_m[m] * x + cos_m[m] * y)
    for m in range(order + 1):
        # P_l^m(z) / sin^m(theta), a polynomial in z (no Condon-Shortley sign)
        p_mm = np.full(k, float(np.prod(np.arange(1, 2 * m, 2))) if m else 1.0)
        prev, cur = np.zeros(k), p_mm
        for l in range(m, order + 1):
            if l == m + 1:
                prev, cur = cur, z * (2 * m + 1) * p_mm
            elif l > m + 1:
                prev, cur = cur, ((2 * l - 1) * z * cur - (l + m - 1) * prev) / (l - m)
            if l < first:
                continue
            norm = math.sqrt((2 * l + 1) / (4 * math.pi)
                             * math.factorial(l - m) / math.factorial(l + m))
            if m == 0:
                np.multiply(cur, norm, out=out[l * l + l - off])
            else:
                c = math.sqrt(2.0) * norm * cur
                np.multiply(c, cos_m[m], out=out[l * l + l + m - off])
                np.multiply(c, sin_m[m], out=out[l * l + l - m - off])
    return out


def real_sh(v: np.ndarray, order: int) -> np.ndarray:
    """(k, (order + 1)^2) the real orthonormal spherical harmonics Y_lm of the unit rows of
    ``v`` (k, 3), column l^2 + l + m for l = 0..order, m = -l..l; they satisfy the
    addition theorem sum_m Y_lm(a) Y_lm(b) = (2l + 1) / (4 pi) P_l(a . b)."""
    v = np.asarray(v, dtype=np.float64)
    return _sh_rows(v[:, 0].copy(), v[:, 1].copy(), v[:, 2].copy(), order).T


def phase_legendre(medium: Medium, order: int) -> np.ndarray:
    """(order + 1,) the Legendre coefficients g_l of the phase function,
    rho(mu) = sum_l (2l + 1) / (4 pi) g_l P_l(mu), g_l = 2 pi integral rho P_l dmu
    (g_0 = 1; HG: g_l = g^l exactly; others by 512-point Gauss-Legendre quadrature)."""
    model = PHASE_MODELS[medium.phase]
    if model == PHASE_MODELS["hg"]:
        return float(medium.g) ** np.arange(order + 1)
    if model == PHASE_MODELS["isotropic"]:
        return np.eye(1, order + 1)[0]
    mu, wq = np.polynomial.legendre.leggauss(512)
    rho = phase_function(medium, mu)
    return np.array([2.0 * math.pi * np.sum(wq * rho * np.polynomial.legendre.legval(
        mu, np.eye(1, l + 1, l)[0])) for l in range(order + 1)])


def phase_tail(medium: Medium, order: int) -> float:
    """The part of the phase function's peak that its Legendre series to ``order`` leaves
    out: 1 - sum_{l <= order} (2l + 1) |g_l| / (4 pi max rho), in [0, 1] (0 for the
    isotropic and, from order 2, the Rayleigh phase)."""
    gl = phase_legendre(medium, order)
    kept = float(np.sum((2 * np.arange(order + 1) + 1) * np.abs(gl)))
    return float(min(1.0, max(0.0, 1.0 - kept / (4.0 * math.pi * phase_max(medium)))))


# ------------------------------------------------------------------ the cluster tree

@dataclass(eq=False)
class ClusterTree:
    """A balanced k-d tree over point lights, stored as a complete binary heap: node 0 is
    the root, node i has children 2i + 1 and 2i + 2, the leaves are the last
    2**depth nodes.  Every node holds its RGB ``power``, scalar ``weight`` (the sum of
    the channels), power-weighted ``centroid``, box ``lo``/``hi``, ``diag`` (the box's
    diagonal), ``mean_dir`` m = sum w_i b_i / sum w_i (|m| = a <= 1, the anisotropy),
    ``channel_dir`` (nodes, 3, 3) the same per colour channel (weights P_ic), and ``sh``
    (nodes, 3, (L + 1)^2 - 1): per channel, the spherical-harmonic coefficients
    (l = 1..L, already times g_l) of the node's angular shape sum_i P_ic rho(b_i . w) / P_c
    minus its mean lobe (docs/pbgi.md); ``sh_live`` marks the nodes where they are not 0.
    Leaf j holds the points ``start[j]:start[j + 1]`` of the
    sorted ``position``/``direction``/``point_power``.  ``phase`` is the (model, g) the
    coefficients were made for."""

    depth: int
    power: np.ndarray
    weight: np.ndarray
    centroid: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    diag: np.ndarray
    mean_dir: np.ndarray
    channel_dir: np.ndarray
    sh: np.ndarray
    sh_live: np.ndarray
    sh_order: int
    start: np.ndarray
    position: np.ndarray
    direction: np.ndarray
    point_power: np.ndarray
    leaf_size: int
    phase: tuple[int, float]

    @property
    def first_leaf(self) -> int:
        return (1 << self.depth) - 1

    def __len__(self) -> int:
        return len(self.weight)


def _int_option(value: Any, name: str, lo: int, hi: int) -> int:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)) \
            or not lo <= value <= hi:
        raise BeamslError(f"'{name}' must be an integer in {lo}..{hi}, got {value!r}", WHERE)
    return int(value)


def build_tree(points: BeamPoints, medium: Medium, leaf_size: int = 8,
               sh_order: int = 4, direction_weight: float | None = None) -> ClusterTree:
    """The cluster tree over ``points`` (those of zero power are left out) for the phase
    function of ``medium``: each level splits every node at its median along its box's
    longest axis (one segmented sort for all nodes of a level), down to leaves of at
    most ``leaf_size`` points; node sums are made leaves first, then pairs of children.
    ``sh_order`` L (0..8) is the order of the directional correction (0: none).
    ``direction_weight`` makes the splits direction-aware: a node's extent is measured
    in (position, direction_weight * D * direction), D the points' bounding-box diagonal,
    so sharply peaked phase functions get clusters of one direction; None picks
    2 tail^2 (``phase_tail`` at order L): 0.006 for HG g = 0.4, 0.96 for g = 0.8."""
    leaf_size = _int_option(leaf_size, "leaf_size", 1, 1 << 30)
    order = _int_option(sh_order, "sh_order", 0, 8)
    weight = points.power.sum(axis=1)
    keep = np.flatnonzero(weight > 0.0)
    pos = np.ascontiguousarray(points.position[keep], dtype=np.float64)
    dirs = np.ascontiguousarray(points.direction[keep], dtype=np.float64)
    pw = np.ascontiguousarray(points.power[keep], dtype=np.float64)
    w = weight[keep]
    n = len(pos)
    depth = 0
    while -(-n // (1 << depth)) > leaf_size:
        depth += 1
    perm = np.arange(n)
    if direction_weight is None:
        direction_weight = 2.0 * phase_tail(medium, order) ** 2
    dw = float(direction_weight) if isinstance(direction_weight, (int, float, np.integer,
                                                                  np.floating)) else math.nan
    if not (math.isfinite(dw) and dw >= 0.0):
        raise BeamslError(f"'direction_weight' must be a finite number >= 0, got "
                          f"{direction_weight!r}", WHERE)
    q = pos
    if dw > 0.0 and n:
        size = float(np.linalg.norm(pos.max(axis=0) - pos.min(axis=0)))
        q = np.concatenate([pos, dw * size * dirs], axis=1)
    for level in range(depth):
        m = 1 << level
        bounds = (np.arange(m + 1) * n) // m  # every node of a level above the leaves has
        p = np.take(q, perm, axis=0)          # more than leaf_size >= 1 points
        lo = np.minimum.reduceat(p, bounds[:-1], axis=0)
        hi = np.maximum.reduceat(p, bounds[:-1], axis=0)
        axis = np.argmax(hi - lo, axis=1)
        node = np.repeat(np.arange(m), np.diff(bounds))
        key = p[np.arange(n), axis[node]]
        perm = perm[np.lexsort((key, node))]
    pos, dirs, pw, w = pos[perm], dirs[perm], pw[perm], w[perm]
    m = 1 << depth
    start = (np.arange(m + 1) * n) // m
    counts = np.diff(start)
    full = np.flatnonzero(counts > 0)
    ncoef = (order + 1) ** 2 - 1
    gl = phase_legendre(medium, order)
    use_sh = order > 0 and bool(np.any(gl[1:] != 0.0))

    def leaf_sums(values: np.ndarray) -> np.ndarray:
        out = np.zeros((m,) + values.shape[1:])
        if len(full):
            out[full] = np.add.reduceat(values, start[full], axis=0)
        return out

    lv_lo = np.full((m, 3), np.inf)
    lv_hi = np.full((m, 3), -np.inf)
    if len(full):
        lv_lo[full] = np.minimum.reduceat(pos, start[full], axis=0)
        lv_hi[full] = np.maximum.reduceat(pos, start[full], axis=0)
    level_arrays = [leaf_sums(pw), leaf_sums(w), leaf_sums(w[:, None] * pos),
                    leaf_sums(w[:, None] * dirs), lv_lo, lv_hi,
                    leaf_sums(pw[:, :, None] * dirs[:, None, :])]
    if use_sh:  # per channel sum_i P_ic Y_lm(b_i), l = 1..L
        yb = _sh_rows(dirs[:, 0].copy(), dirs[:, 1].copy(), dirs[:, 2].copy(), order, 1)
        level_arrays.append(leaf_sums(pw[:, :, None] * yb.T[:, None, :]))
        del yb
    levels = [level_arrays]
    reducers = [np.sum, np.sum, np.sum, np.sum, np.min, np.max, np.sum, np.sum]
    for level in range(depth - 1, -1, -1):
        half = 1 << level
        levels.append([f(a.reshape((half, 2) + a.shape[1:]), axis=1)
                       for f, a in zip(reducers, levels[-1])])
    levels.reverse()  # root first: heap order
    parts = [np.concatenate(arrs) for arrs in zip(*levels)]
    power, wsum, csum, dsum, lo, hi = parts[:6]
    live = wsum > 0.0
    safe = np.where(live, wsum, 1.0)[:, None]
    centroid = np.where(live[:, None], csum / safe, 0.0)
    mean_dir = np.where(live[:, None], dsum / safe, 0.0)
    lo = np.where(live[:, None], lo, 0.0)
    hi = np.where(live[:, None], hi, 0.0)
    diag = np.linalg.norm(hi - lo, axis=1)
    nodes = len(wsum)
    pc = np.where(power > 0.0, power, 1.0)  # (nodes, 3)
    channel_dir = np.where((power > 0.0)[:, :, None], parts[6] / pc[:, :, None], 0.0)
    if use_sh:
        # per channel the residual shape (sum_i P_ic Y(b_i) / P_c - a_c Y(m_hat_c)) g_l
        # (its l = 0 part is 0)
        lvec = np.repeat(np.arange(1, order + 1), 2 * np.arange(1, order + 1) + 1)
        sh = np.empty((3, ncoef, nodes))
        for c in range(3):
            mc = channel_dir[:, c]
            a = np.linalg.norm(mc, axis=1)
            m_hat = np.where((a > 0.0)[:, None], mc / np.where(a > 0.0, a, 1.0)[:, None],
                             np.array([0.0, 0.0, 1.0]))
            ym = _sh_rows(m_hat[:, 0].copy(), m_hat[:, 1].copy(), m_hat[:, 2].copy(), order,
                          1)
            sh[c] = (parts[7][:, c, :].T / pc[:, c] - a * ym) * gl[lvec][:, None]
        sh_live = np.abs(sh).max(axis=(0, 1)) > 1e-12
        sh = np.ascontiguousarray(sh.transpose(2, 0, 1))  # rows per node: fast gathers
    else:
        sh = np.zeros((nodes, 3, 0))
        sh_live = np.zeros(nodes, dtype=bool)
    return ClusterTree(depth, power, wsum, centroid, lo, hi, diag, mean_dir, channel_dir,
                       sh, sh_live,
                       order if use_sh else 0, start, pos, dirs, pw, leaf_size,
                       (medium.phase_model, float(medium.g)))


# ------------------------------------------------------------------ irradiance

def _receivers(x: Any, n: Any) -> tuple[np.ndarray, np.ndarray]:
    try:
        xa = np.asarray(x, dtype=np.float64)
        na = np.asarray(n, dtype=np.float64)
    except (TypeError, ValueError):
        raise BeamslError("'x' and 'n' must hold numbers", WHERE) from None
    if xa.ndim != 2 or xa.shape[1] != 3 or na.shape != xa.shape:
        raise BeamslError(f"'x' and 'n' must both have shape (m, 3), got {xa.shape} and "
                          f"{na.shape}", WHERE)
    if not (np.all(np.isfinite(xa)) and np.all(np.isfinite(na))):
        raise BeamslError("'x' and 'n' must be finite", WHERE)
    norm = np.linalg.norm(na, axis=1)
    if np.any(norm == 0.0):
        raise BeamslError(f"normal {int(np.flatnonzero(norm == 0.0)[0])} has zero length",
                          WHERE)
    return xa, na / norm[:, None]


def _rows(a: np.ndarray, i: np.ndarray) -> np.ndarray:
    """a[i] for the rows i: np.take, many times faster than fancy indexing of (n, 3)."""
    return np.take(a, i, axis=0)


def _geometry(x: np.ndarray, n: np.ndarray, y: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """w = (x - y) / d (k, 3), d (k,), and max(0, n . -w) / d^2 (k,): 0 where x = y."""
    w = x - y
    d = np.sqrt(np.einsum("ij,ij->i", w, w))
    ok = d > 0.0
    inv_d = np.divide(1.0, d, out=np.zeros_like(d), where=ok)
    w *= inv_d[:, None]
    cos_r = -np.einsum("ij,ij->i", n, w)
    np.maximum(cos_r, 0.0, out=cos_r)
    return w, d, cos_r * inv_d * inv_d


def _deliver(out: np.ndarray, r: np.ndarray, power: np.ndarray, scale: np.ndarray,
             x: np.ndarray, y: np.ndarray, w: np.ndarray, d: np.ndarray, medium: Medium,
             occluders: Occluders | None) -> None:
    """out[r] += power (k, 3) * scale (k,) * T(y, x) [* V(x, y)], summed by receiver;
    ``power`` is the intensity towards x, x (k, 3) the receivers, y the lights, w and d
    from ``_geometry``."""
    live = np.flatnonzero(scale > 0.0)
    if occluders is not None and len(occluders) and len(live):
        hits = occluders.intersect(_rows(x, live), -_rows(w, live), d[live])
        live = live[hits.surface < 0]
    if len(live) < len(r):
        r, scale, d = r[live], scale[live], d[live]
        power, y, w = _rows(power, live), _rows(y, live), _rows(w, live)
    if not len(r):
        return
    e = medium.transmittance(y, w, d)
    e *= scale[:, None]
    e *= power
    m = len(out)
    for c in range(3):
        out[:, c] += np.bincount(r, e[:, c], m)


def _points_to(out: np.ndarray, r: np.ndarray, xa: np.ndarray, na: np.ndarray,
               y: np.ndarray, b: np.ndarray, power: np.ndarray, medium: Medium,
               occluders: Occluders | None) -> None:
    """Point lights at ``y`` travelling along ``b`` to the receivers ``r``: I = P rho(b . w)."""
    x = _rows(xa, r)
    w, d, geo = _geometry(x, _rows(na, r), y)
    geo *= phase_function(medium, np.einsum("ij,ij->i", b, w))
    _deliver(out, r, power, geo, x, y, w, d, medium, occluders)


def _clusters_to(out: np.ndarray, r: np.ndarray, k: np.ndarray, xa: np.ndarray,
                 na: np.ndarray, t: ClusterTree, medium: Medium,
                 occluders: Occluders | None) -> None:
    """Tree nodes ``k`` as single lights at their centroids to the receivers ``r``: per
    channel I_c = P_c s_c(w), the shape s_c(w) = a_c rho(m_hat_c . w) + (1 - a_c) / 4 pi
    + sum_lm R_c,lm Y_lm(w), clamped at 0."""
    x, y = _rows(xa, r), _rows(t.centroid, k)
    w, d, geo = _geometry(x, _rows(na, r), y)
    m = np.take(t.channel_dir, k, axis=0)       # (p, 3 channels, 3)
    cos_a = np.einsum("pcj,pj->pc", m, w)       # a_c cos
    a = np.sqrt(np.einsum("pcj,pcj->pc", m, m))
    inv_a = np.divide(1.0, a, out=np.zeros_like(a), where=a > 0.0)
    cos_p = np.clip(cos_a * inv_a, -1.0, 1.0)
    shape = a * phase_function(medium, cos_p) + (1.0 - a) * INV_4PI
    if t.sh_order:
        live = np.flatnonzero(t.sh_live[k] & (geo > 0.0))
        for s0 in range(0, len(live), SH_PAIRS):
            j = live[s0:s0 + SH_PAIRS]
            wj = _rows(w, j)
            ylm = _sh_rows(wj[:, 0].copy(), wj[:, 1].copy(), wj[:, 2].copy(), t.sh_order, 1)
            shape[j] += np.einsum("pcj,jp->pc", np.take(t.sh, k[j], axis=0), ylm)
        np.maximum(shape, 0.0, out=shape)
    shape *= _rows(t.power, k)
    _deliver(out, r, shape, geo, x, y, w, d, medium, occluders)


def _shadow_set(occluders: Occluders | None, shadow: bool) -> Occluders | None:
    if shadow and occluders is None:
        raise BeamslError("'shadow' needs 'occluders'", WHERE)
    return occluders if shadow else None


def brute_force_irradiance(x: Any, n: Any, points: BeamPoints, medium: Medium,
                           occluders: Occluders | None = None,
                           shadow: bool = False) -> np.ndarray:
    """(m, 3) the exact irradiance at the receivers ``x`` with normals ``n`` (m, 3): the sum
    over every point light, float64, in chunks of at most PAIRS (receiver, point) pairs;
    with ``shadow`` one shadow ray through ``occluders`` per pair."""
    xa, na = _receivers(x, n)
    occ = _shadow_set(occluders, shadow)
    out = np.zeros((len(xa), 3))
    k = len(points)
    if not k or not len(xa):
        return out
    for p0 in range(0, k, PAIRS):  # points in pieces, receivers in blocks
        p1 = min(k, p0 + PAIRS)
        kk = p1 - p0
        step = max(1, PAIRS // kk)
        y_all = points.position[p0:p1]
        for r0 in range(0, len(xa), step):
            r1 = min(len(xa), r0 + step)
            r = np.repeat(np.arange(r0, r1), kk)
            reps = r1 - r0
            _points_to(out, r, xa, na, np.tile(y_all, (reps, 1)),
                       np.tile(points.direction[p0:p1], (reps, 1)),
                       np.tile(points.power[p0:p1], (reps, 1)), medium, occ)
    return out


def indirect_irradiance(x: Any, n: Any, points: BeamPoints, medium: Medium, *,
                        theta: float = 0.3, leaf_size: int = 8, sh_order: int = 4,
                        spread: float = 0.05, direction_weight: float | None = None,
                        occluders: Occluders | None = None, shadow: bool = False,
                        tree: ClusterTree | None = None,
                        stats: dict[str, Any] | None = None) -> np.ndarray:
    """(m, 3) the irradiance at the receivers ``x`` with normals ``n`` (m, 3) from the point
    lights ``points``, through the cluster tree (built here, with ``leaf_size``,
    ``sh_order`` and ``direction_weight``, unless ``tree`` is given; a given tree must be
    ``build_tree(points, medium, ...)``).

    A node is one light for a receiver when its box diagonal < ``theta`` times the
    distance to its centroid (Barnes-Hut) and its directions are coherent enough for the
    phase function: (1 - a) tail^2 <= ``spread`` (1 - |g_1|)^2, a its anisotropy, tail
    the part of the phase's peak its order-L series misses (``phase_tail``), g_1 the
    phase's mean cosine (``spread = inf`` turns this off); otherwise its children are
    tried, and a leaf that fails is summed point by point.  ``theta = 0`` is the exact
    sum.  With ``shadow`` a shadow ray
    through ``occluders`` goes from the receiver to each node used (to its centroid) and
    to each point of the leaves summed exactly.  ``stats``, if given, receives the counts
    of (receiver, node) pairs (``far_pairs``) and (receiver, point) pairs
    (``near_pairs``) evaluated."""
    xa, na = _receivers(x, n)
    th = float(theta) if isinstance(theta, (int, float, np.integer, np.floating)) \
        and not isinstance(theta, (bool, np.bool_)) else math.nan
    if not (math.isfinite(th) and th >= 0.0):
        raise BeamslError(f"'theta' must be a finite number >= 0, got {theta!r}", WHERE)
    spread = float(spread) if isinstance(spread, (int, float, np.integer, np.floating)) \
        and not isinstance(spread, (bool, np.bool_)) else math.nan
    if not spread >= 0.0:
        raise BeamslError(f"'spread' must be a number >= 0 (inf: off), got {spread!r}", WHERE)
    occ = _shadow_set(occluders, shadow)
    t = tree if tree is not None else build_tree(points, medium, leaf_size, sh_order,
                                                 direction_weight)
    if t.phase != (medium.phase_model, float(medium.g)):
        raise BeamslError("the tree was built for another phase function than the "
                          "medium's", WHERE)
    m = len(xa)
    out = np.zeros((m, 3))
    n_far = n_near = 0
    if m and len(t.position):
        aniso = np.linalg.norm(t.mean_dir, axis=1)
        # the directional criterion (docstring): incoherent nodes are opened
        g1 = abs(float(phase_legendre(medium, 1)[1]))
        coherent = (1.0 - aniso) * phase_tail(medium, t.sh_order) ** 2 <= spread * (1.0 - g1) ** 2
        th2 = th * th
        first_leaf = t.first_leaf
        counts = np.diff(t.start)
        # a stack of frontier pieces: (receiver, node) pairs, all nodes of one level
        stack: list[tuple[np.ndarray, np.ndarray]] = [
            (np.arange(r0, min(m, r0 + PAIRS)), np.zeros(min(m, r0 + PAIRS) - r0, np.int64))
            for r0 in range(0, m, PAIRS)]
        while stack:
            r, k = stack.pop()
            v = _rows(xa, r) - _rows(t.centroid, k)
            diag = t.diag[k]
            acc = (diag * diag < th2 * np.einsum("ij,ij->i", v, v)) & coherent[k]
            ia = np.flatnonzero(acc)
            if len(ia):
                _clusters_to(out, r[ia], k[ia], xa, na, t, medium, occ)
                n_far += len(ia)
            rest = np.flatnonzero(~acc)
            if not len(rest):
                continue
            r, k = r[rest], k[rest]
            if k[0] >= first_leaf:  # leaves: every point exactly, PAIRS points at a time
                leaf = k - first_leaf
                c = counts[leaf]
                n_near += int(c.sum())
                cum = np.cumsum(c)
                cuts = np.unique(np.searchsorted(cum, np.arange(PAIRS, cum[-1], PAIRS)) + 1)
                for i0, i1 in zip(np.concatenate([[0], cuts]),
                                  np.concatenate([cuts, [len(c)]])):
                    if i1 <= i0:
                        continue
                    cc = c[i0:i1]
                    rr = np.repeat(r[i0:i1], cc)
                    offs = np.repeat(np.cumsum(cc) - cc, cc)
                    p = np.repeat(t.start[leaf[i0:i1]], cc) + (np.arange(len(rr)) - offs)
                    _points_to(out, rr, xa, na, _rows(t.position, p), _rows(t.direction, p),
                               _rows(t.point_power, p), medium, occ)
                continue
            r2 = np.repeat(r, 2)
            k2 = np.stack([2 * k + 1, 2 * k + 2], axis=1).reshape(-1)
            live = t.weight[k2] > 0.0
            r2, k2 = r2[live], k2[live]
            for s0 in range(0, len(r2), PAIRS):
                stack.append((r2[s0:s0 + PAIRS], k2[s0:s0 + PAIRS]))
    if stats is not None:
        stats.update(far_pairs=n_far, near_pairs=n_near)
    return out


def indirect_radiance(x: Any, n: Any, albedo: Any, points: BeamPoints, medium: Medium,
                      **options: Any) -> np.ndarray:
    """(m, 3) the radiance a Lambertian surface of ``albedo`` ((m, 3) or (3,)) sends out
    from the beams' light: albedo / pi * ``indirect_irradiance(x, n, points, medium,
    **options)``."""
    e = indirect_irradiance(x, n, points, medium, **options)
    return np.asarray(albedo, dtype=np.float64) / math.pi * e


__all__ = ["BeamPoints", "ClusterTree", "beam_samples", "build_tree", "phase_function",
           "phase_legendre", "phase_tail", "real_sh", "indirect_irradiance",
           "brute_force_irradiance", "indirect_radiance"]
