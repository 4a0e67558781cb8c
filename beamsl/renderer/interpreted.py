"""The float64 reference renderer: float64 geometry and the reference interpreter over
every pixel x segment pair.  Slow by design; it is what the kernels are tested against."""
from __future__ import annotations

import time
from typing import Any, Mapping

import numpy as np

from ..lang.interp import Interpreter
from .beams import Beams
from .bind import Binding, RenderResult
from .camera import Camera
from .geometry import beam_samples
from .progress import Progress

PAIRS_PER_CHUNK = 1_000_000


def render_interp(binding: Binding, beams: Beams, camera: Camera) -> RenderResult:
    """Render every pixel x segment pair of ``beams`` seen by ``camera`` in float64."""
    t0 = time.perf_counter()
    cam = np.asarray(camera.position, dtype=np.float64)
    seg = beams.segments(cam, dtype=np.float64)
    dirs = camera.ray_directions().reshape(-1, 3)
    tmax = camera.ray_tmax().reshape(-1)
    npix, nseg = dirs.shape[0], len(seg.radius)
    options = binding.options
    interp = Interpreter(binding.shader.program, binding.values, binding.textures)
    scene = binding.scene
    attrs = binding.attributes(seg)
    out = np.zeros((npix, 3), dtype=np.float64)
    step = max(1, PAIRS_PER_CHUNK // max(nseg, 1))
    hits = 0
    with Progress(npix if nseg else 0, options.progress, unit="px") as bar:
        for p0 in range(0, npix if nseg else 0, step):
            p1 = min(npix, p0 + step)
            smp = beam_samples(dirs[p0:p1, None, :], tmax[p0:p1, None], seg.start[None],
                               seg.direction[None], seg.length[None], seg.radius[None],
                               kernel=options.kernel)
            pi, si = np.nonzero(smp["hit"])
            if pi.size:
                hits += pi.size
                at = {k: smp[k][pi, si] for k in (*SAMPLE_NAMES, "v", "p")}
                env = sample_env(scene, at, dirs[p0 + pi], seg, si, cam, attrs,
                                 binding.medium.bounds)
                res = interp.run(env, pi.size)["contribution"]
                np.add.at(out, p0 + pi, res.T)
            bar.update(p1)
    image = out.reshape(camera.height, camera.width, 3)
    stats = {"backend": "interp", "segments": nseg, "pairs": hits,
             "total_s": time.perf_counter() - t0}
    return RenderResult(image, stats)


def box_entry(dirs: np.ndarray, cam: np.ndarray, bounds: Any) -> np.ndarray:
    """Where each ray from ``cam`` along ``dirs`` (N, 3) enters the box ``bounds`` (0 from
    inside or with no box), in float64."""
    if bounds is None:
        return np.zeros(len(dirs))
    lo, hi = (np.asarray(b, dtype=np.float64) - cam for b in bounds)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / dirs
        a, b = lo * inv, hi * inv
    near = np.where(np.isnan(a), -np.inf, np.fmin(a, b))  # 0 * inf: the ray's own plane
    return np.maximum(near.max(axis=1), 0.0)


SAMPLE_NAMES = ("u", "z", "theta", "cos_theta", "sin_theta", "inv_sin_theta", "chord")


def sample_env(scene: Mapping[str, Any], at: Mapping[str, np.ndarray], dirs: np.ndarray,
               seg: Any, si: np.ndarray, cam: np.ndarray,
               attrs: Mapping[str, np.ndarray], bounds: Any = None) -> dict[str, Any]:
    """The interpreter's globals for N pixel x segment pairs: ``at`` holds the N samples'
    fields (``beam_samples`` output picked at the pairs), ``dirs`` (N, 3) their rays,
    ``si`` their segment indices; ``bounds`` is the medium's box (None: everywhere)."""
    env: dict[str, Any] = dict(scene)
    for name in SAMPLE_NAMES:
        env[name] = at[name]
    env["medium_entry"] = box_entry(dirs, cam, bounds)
    env["v"] = at["v"] + seg.v0[si]
    env["P"] = (at["p"] + cam).T
    env["I"] = dirs.T
    env["beamID"] = seg.beam_id[si].astype(np.int64)
    env["power"] = seg.power[si].T
    env["radius"] = seg.radius[si]
    env["length"] = seg.total_length[si]
    env["beam_dir"] = seg.direction[si].T
    env["beam_start"] = (seg.beam_start[si] + cam).T
    for name, a in attrs.items():
        env[name] = a[si].T if a.ndim == 2 else a[si]
    return env
