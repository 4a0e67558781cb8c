"""Surface photons lit by photon mapping (the paper's Section 4: "the endpoints of the photon
beams are surface photons and are used for density estimation of Ls"; Jensen 1996).

The irradiance at a surface point x with normal n is estimated from the photons arriving
near it on the same side of a surface:

    E(x) = sum over the k nearest photons p of  Phi_p K(|x - x_p|, r),
    K(d, r) = 2 / (pi r^2) (1 - d^2 / r^2)        (Epanechnikov in the plane, integral 1)

with r the distance to the k-th nearest photon (at most ``max_radius``), counting only
photons whose surface normal is within 60 degrees of n (a photon on the far side of a thin
wall, or round a corner, is not light here).  The surface's radiance is albedo / pi * E.
It is consistent: the error falls as photons grow and k grows more slowly than them.

Photons of depth 0 came straight from a light: the scene lights those surfaces exactly
with shadow rays (surfaces.py), so the indirect term takes depth >= 1 photons only
(``min_depth``), as a renderer with next-event estimation does.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..base.diagnostics import BeamslError
from ..generation.photons import SurfacePhotons

WHERE = "surfaces.photons"
MAX_K = 4096
SAME_SIDE = 0.5  # cos 60 degrees
QUERY_ROWS = 1 << 14  # receivers per k-d tree query: bounds the (rows, k) temporaries


@dataclass
class PhotonMap:
    """How surface photons light surfaces: ``k`` nearest photons per estimate, no farther
    than ``max_radius``, of depth ``min_depth`` or more, scaled by ``gain``."""

    k: int = 64
    max_radius: float = math.inf
    min_depth: int = 1
    gain: float = 1.0

    def __post_init__(self) -> None:
        if isinstance(self.k, bool) or not isinstance(self.k, (int, np.integer)) \
                or not 1 <= self.k <= MAX_K:
            raise BeamslError(f"'k' must be an integer in 1..{MAX_K}, got {self.k!r}", WHERE)
        r = float(self.max_radius)
        if not (r > 0.0):
            raise BeamslError(f"'max_radius' must be > 0, got {self.max_radius!r}", WHERE)
        if isinstance(self.min_depth, bool) or not isinstance(self.min_depth, (int, np.integer)) \
                or self.min_depth < 0:
            raise BeamslError(f"'min_depth' must be an integer >= 0, got {self.min_depth!r}",
                              WHERE)
        g = float(self.gain)
        if not (math.isfinite(g) and g >= 0.0):
            raise BeamslError(f"'gain' must be a finite number >= 0, got {self.gain!r}", WHERE)


def photon_irradiance(x: Any, n: Any, photons: SurfacePhotons, options: PhotonMap
                      ) -> np.ndarray:
    """(m, 3) irradiance at the points ``x`` (m, 3) with unit normals ``n`` (m, 3), facing
    the side being lit, from ``photons`` by k-nearest density estimation."""
    from scipy.spatial import cKDTree
    x = np.asarray(x, dtype=np.float64).reshape(-1, 3)
    n = np.asarray(n, dtype=np.float64).reshape(-1, 3)
    out = np.zeros((len(x), 3))
    keep = (photons.depth >= options.min_depth) & (photons.power.max(axis=1) > 0.0)
    pos, nrm, power = photons.position[keep], photons.normal[keep], photons.power[keep]
    if not len(pos) or not len(x):
        return out
    tree = cKDTree(pos)
    k = min(options.k, len(pos))
    bound = options.max_radius if math.isfinite(options.max_radius) else np.inf
    for a in range(0, len(x), QUERY_ROWS):
        b = min(len(x), a + QUERY_ROWS)
        dist, idx = tree.query(x[a:b], k=k, distance_upper_bound=bound)
        dist, idx = dist.reshape(b - a, k), idx.reshape(b - a, k)
        found = idx < len(pos)
        safe = np.where(found, idx, 0)
        side = np.einsum("rkj,rj->rk", nrm[safe], n[a:b]) > SAME_SIDE
        use = found & side
        # the radius: the k-th neighbour's distance, or the bound where fewer were in it
        r = np.where(found[:, -1], dist[:, -1], bound)
        r = np.where(np.isfinite(r), r, np.where(found, dist, 0.0).max(axis=1))
        with np.errstate(divide="ignore", invalid="ignore"):
            w = np.where(use & (r[:, None] > 0.0),
                         2.0 / (math.pi * r[:, None] ** 2) * (1.0 - (dist / r[:, None]) ** 2),
                         0.0)
        w = np.maximum(np.nan_to_num(w, nan=0.0, posinf=0.0), 0.0)
        out[a:b] = np.einsum("rk,rkc->rc", w, power[safe])
    return out * options.gain


__all__ = ["PhotonMap", "photon_irradiance"]
