"""The participating medium, and Section 5's deduction of sigma from target colours."""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..base.diagnostics import BeamslError
from ..base.values import check_bounds
from ..lang.shader_kinds import PHASE_MODELS


def box_span(o: np.ndarray, d: np.ndarray, lo: np.ndarray, hi: np.ndarray
             ) -> tuple[np.ndarray, np.ndarray]:
    """Entry and exit distances (n,) of the rays ``o + t d`` with the box (entry clamped
    at 0; entry > exit where a ray misses)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / d
        ta = (lo - o) * inv
        tb = (hi - o) * inv
    flat = d == 0.0
    inside = (o >= lo) & (o <= hi)
    near = np.where(flat, np.where(inside, -np.inf, np.inf), np.minimum(ta, tb))
    far = np.where(flat, np.where(inside, np.inf, -np.inf), np.maximum(ta, tb))
    return np.maximum(near.max(axis=1), 0.0), far.min(axis=1)


def _shown(value: object) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _rgb(value: object, name: str, where: str | None = None, positive: bool = False) -> np.ndarray:
    try:
        if np.asarray(value).dtype.kind in "bUSVMm":  # bools, strings, dates
            raise TypeError
        a = np.asarray(value, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError, OverflowError):
        raise BeamslError(f"'{name}' must be a number or 3 numbers, got {_shown(value)}",
                          where) from None
    if a.size == 1:
        a = np.repeat(a, 3)
    if a.size != 3:
        raise BeamslError(f"'{name}' must be a number or 3 numbers, got {a.size}", where)
    if not np.all(np.isfinite(a)):
        raise BeamslError(f"'{name}' is not finite ({a.tolist()})", where)
    if np.any(np.abs(a) > np.finfo(np.float32).max):
        raise BeamslError(f"'{name}' is outside the float32 range of the renderer "
                          f"({a.tolist()})", where)
    if np.any(a < 0) or (positive and np.any(a <= 0)):
        raise BeamslError(f"'{name}' must be {'positive' if positive else '>= 0'}, got "
                          f"{a.tolist()}", where)
    return a


def _scalar(value: object, name: str, lo: float, hi: float, closed: bool = False) -> float:
    """A finite number in (lo, hi), or [lo, hi) with ``closed``."""
    ok = isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(
        value, (bool, np.bool_))
    try:
        x = float(value) if ok else math.nan  # type: ignore[arg-type]
    except OverflowError:
        x = math.nan
    if not (math.isfinite(x) and (lo <= x if closed else lo < x) and x < hi):
        left = "[" if closed else "("
        right = ")" if math.isfinite(hi) else ""
        span = f"{left}{lo:g}, {hi:g}{right}" if math.isfinite(hi) else f">= {lo:g}"
        raise BeamslError(f"{name} must be {'in ' + span if math.isfinite(hi) else span}, "
                          f"got {_shown(value)}")
    return x


@dataclass
class Medium:
    """A homogeneous medium: RGB sigma_s and sigma_a, and a phase function
    (``isotropic``, ``hg``/``henyey-greenstein`` with ``g``, ``schlick`` with ``g`` as k,
    ``rayleigh``), filling the box ``bounds`` ((min, max)) or, with None, everywhere.
    Camera rays attenuate only inside the box (the ``medium_entry`` global)."""

    sigma_s: np.ndarray = field(default_factory=lambda: np.full(3, 0.1))
    sigma_a: np.ndarray = field(default_factory=lambda: np.zeros(3))
    phase: str = "isotropic"
    g: float = 0.0
    bounds: tuple[np.ndarray, np.ndarray] | None = None

    def __post_init__(self) -> None:
        self.sigma_s = _rgb(self.sigma_s, "sigma_s")
        self.sigma_a = _rgb(self.sigma_a, "sigma_a")
        if not isinstance(self.phase, str) or self.phase not in PHASE_MODELS:
            raise BeamslError(f"unknown phase function {_shown(self.phase)} (choose from "
                              f"{', '.join(sorted(PHASE_MODELS))})")
        self.g = _scalar(self.g, "phase asymmetry g", -1.0, 1.0)
        if self.bounds is not None:
            self.bounds = check_bounds(self.bounds, None)

    @property
    def sigma_t(self) -> np.ndarray:
        return self.sigma_s + self.sigma_a

    @property
    def phase_model(self) -> int:
        return PHASE_MODELS[self.phase]

    def transmittance(self, o: np.ndarray, d: np.ndarray, t: np.ndarray) -> np.ndarray:
        """exp(-sigma_t L) (n, 3) along the rays ``o + s d`` (unit ``d``) for s in [0, t]
        (n,), L the part inside the medium's box (all of it without one); 0 for an endless
        ray through the medium."""
        t = np.asarray(t, dtype=np.float64)
        if self.bounds is None:
            length = t
        else:
            near, far = box_span(np.asarray(o, np.float64), np.asarray(d, np.float64),
                                 *self.bounds)
            length = np.maximum(np.minimum(far, t) - near, 0.0)
        with np.errstate(invalid="ignore"):
            tau = self.sigma_t * length[:, None]
        return np.exp(-np.where(np.isnan(tau), 0.0, tau))  # 0 * inf: no extinction
