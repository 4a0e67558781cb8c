"""Section 5 of the paper: the medium (and beam power) that give two target colours.

The colour C(v) of a beam at distance v along it, seen perpendicularly from distance z, is
Equation 4's ``sigma_s Phi exp(-sigma_t z) exp(-sigma_t v)``: the beam's radiance integrated
across its width, without the phase function (constant in that view).  C1 = C(0) and
C2 = C(d) give, per channel, with the power Phi fixed (Equation 6, d the canonical distance)

    sigma_t = -log(C2 / C1) / d,    sigma_s = (C1 / Phi) (C1 / C2)^(z / d)

and with the albedo alpha fixed instead (Equation 7)

    sigma_s = -alpha log(C2 / C1) / d,    Phi = (C1 / sigma_s) (C1 / C2)^(z / d).

``nearest`` replaces targets no physical medium gives by the nearest ones that one does;
distances between colours are measured in log space (ratios), as the equations are.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..base.diagnostics import BeamslError
from .medium import Medium

CHANNELS = "rgb"
MIN_DROP = 0.01      # nearest, albedo fixed: C2 at least this fraction below C1
ZERO_FLOOR = 1e-6    # nearest: a C2 <= 0 is raised to this fraction of C1
_F32_MAX = float(np.finfo(np.float32).max)
_LABELS = {"c1": "C1", "c2": "C2", "power": "power", "albedo": "albedo"}


class TargetError(BeamslError):
    """Targets no physical medium gives.  ``target`` names the input at fault (``c1``,
    ``c2``, ``power``, ``albedo``, ``distance``, ``eye_distance``; None: the combination)
    and ``channel`` its channel (0..2; None: all), so front ends can name their own key."""

    def __init__(self, message: str, target: str | None = None, channel: int | None = None,
                 where: str | None = None):
        super().__init__(message, where)
        self.target = target
        self.channel = channel

    def __reduce__(self) -> tuple:
        return (type(self), (self.message, self.target, self.channel, self.where))


@dataclass(frozen=True)
class Deduced:
    """Per-channel (RGB, float64) medium and beam power for two target colours.

    ``c1``/``c2`` are the colours these parameters give (the targets, unless ``nearest``
    changed them); ``notes[k]`` says what ``nearest`` changed in channel k ("" nothing)."""

    sigma_s: np.ndarray
    sigma_a: np.ndarray
    power: np.ndarray
    c1: np.ndarray
    c2: np.ndarray
    distance: float
    eye_distance: float
    equation: int                       # 6: power fixed, 7: albedo fixed
    notes: tuple[str, str, str] = ("", "", "")

    @property
    def sigma_t(self) -> np.ndarray:
        return self.sigma_s + self.sigma_a

    @property
    def albedo(self) -> np.ndarray:
        st = self.sigma_t
        return np.divide(self.sigma_s, st, out=np.zeros(3), where=st > 0)

    @property
    def changed(self) -> bool:
        return any(self.notes)

    def color(self, v: float) -> np.ndarray:
        """Equation 4: the colour these parameters give at distance ``v`` along the beam."""
        st = self.sigma_t
        return self.sigma_s * self.power * np.exp(-st * (self.eye_distance + v))

    def medium(self, phase: str = "isotropic", g: float = 0.0,
               bounds: Any = None) -> Medium:
        return Medium(self.sigma_s, self.sigma_a, phase, g, bounds)

    def to_dict(self) -> dict[str, Any]:
        return {"equation": self.equation, "sigma_s": self.sigma_s.tolist(),
                "sigma_a": self.sigma_a.tolist(), "sigma_t": self.sigma_t.tolist(),
                "albedo": self.albedo.tolist(), "power": self.power.tolist(),
                "c1": self.c1.tolist(), "c2": self.c2.tolist(), "distance": self.distance,
                "eye_distance": self.eye_distance, "changed": self.changed,
                "notes": {ch: n for ch, n in zip(CHANNELS, self.notes) if n}}


def _exp(x: float) -> float:
    return math.exp(x) if x < 709.0 else math.inf


def _g(x: float) -> str:
    return f"{x:.6g}"


def _triple(value: object, target: str) -> np.ndarray:
    """``value`` as 3 float64s (one number is grey); finiteness is checked per channel."""
    label = _LABELS[target]
    ok = not isinstance(value, (str, bytes, bool, np.bool_)) and value is not None
    try:
        a = np.asarray(value, dtype=np.float64).reshape(-1) if ok else None
    except (TypeError, ValueError, OverflowError):
        a = None
    if a is None or a.size not in (1, 3) or (np.asarray(value).dtype.kind in "bUSVMmO"):
        raise TargetError(f"{label} must be a number or 3 numbers (r, g, b), got "
                          f"{value!r:.60}", target)
    a = np.repeat(a, 3) if a.size == 1 else a
    for k in range(3):
        if not math.isfinite(a[k]):
            raise TargetError(f"channel {CHANNELS[k]}: {label} = {a[k]} is not a finite "
                              "number", target, k)
    return a


def _distance(value: object, target: str, positive: bool) -> float:
    name = target.replace("_", " ")
    ok = isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(
        value, (bool, np.bool_))
    x = float(value) if ok else math.nan  # type: ignore[arg-type]
    if not (math.isfinite(x) and (x > 0 if positive else x >= 0)):
        raise TargetError(f"{name} must be a finite number {'> 0' if positive else '>= 0'}"
                          f", got {value!r:.60}", target)
    return x


def _boundary(x: float, y: float, k: float, z: float, d: float) -> float:
    """The sigma_s = sigma_t = t whose colours (log C1, log C2) = (k + log t - t z,
    k + log t - t (z + d)) lie nearest (x, y): a 1D search over log t."""
    def cost(q: np.ndarray) -> np.ndarray:
        t = np.exp(q)
        cx = k + q - t * z
        return (cx - x) ** 2 + (cx - t * d - y) ** 2

    q = np.linspace(-40.0, 25.0, 6501)
    i = int(np.argmin(cost(q)))
    lo, hi = q[max(i - 1, 0)], q[min(i + 1, q.size - 1)]
    inv_phi = (math.sqrt(5.0) - 1.0) / 2.0
    for _ in range(80):  # golden section in the bracket around the best grid point
        a, b = hi - inv_phi * (hi - lo), lo + inv_phi * (hi - lo)
        ca, cb = cost(np.array([a, b]))
        lo, hi = (lo, b) if ca < cb else (a, hi)
    return math.exp(0.5 * (lo + hi))


def deduce(c1: object, c2: object, distance: object = 1.0, *, power: object = None,
           albedo: object = None, eye_distance: object = 0.0,
           nearest: bool = False) -> Deduced:
    """The medium (and power) whose beam has colour ``c1`` at its start and ``c2`` at
    ``distance`` along it, seen perpendicularly from ``eye_distance``: Equation 6 with
    ``power`` given, Equation 7 with ``albedo`` given (exactly one of them).  Colours are
    one number (grey) or r, g, b.  Targets no physical medium gives raise TargetError
    naming the channel; with ``nearest`` the nearest physical answer is returned instead,
    its ``notes`` saying what changed in each channel."""
    d = _distance(distance, "distance", positive=True)
    z = _distance(eye_distance, "eye_distance", positive=False)
    if (power is None) == (albedo is None):
        raise TargetError("give exactly one of power (Equation 6: the beams' power is "
                          "fixed) and albedo (Equation 7: the power is deduced)")
    t1, t2 = _triple(c1, "c1"), _triple(c2, "c2")
    fixed = _triple(power if albedo is None else albedo, "power" if albedo is None else "albedo")
    by_power = albedo is None
    hint = "; or ask for the nearest physical answer"
    sigma_s, sigma_t, phi = np.zeros(3), np.zeros(3), np.zeros(3)
    out1, out2 = t1.copy(), t2.copy()
    notes = ["", "", ""]
    for k, ch in enumerate(CHANNELS):
        a, b, f = t1[k], t2[k], fixed[k]
        said: list[str] = []
        if by_power and f <= 0:
            raise TargetError(f"channel {ch}: power = {_g(f)} must be > 0", "power", k)
        if not by_power:
            if f <= 0:
                raise TargetError(f"channel {ch}: albedo = {_g(f)} must be in (0, 1]",
                                  "albedo", k)
            if f > 1:
                if not nearest:
                    raise TargetError(f"channel {ch}: albedo = {_g(f)} is above 1: the "
                                      "medium would scatter more light than it removes "
                                      "(sigma_s > sigma_t)" + hint, "albedo", k)
                said.append(f"albedo {_g(f)} lowered to 1")
                f = 1.0
        if a <= 0:
            if not nearest:
                raise TargetError(f"channel {ch}: C1 = {_g(a)} must be > 0 (a beam's colour "
                                  "at its start is positive)" + hint, "c1", k)
            notes[k] = "; ".join(said + [f"C1 = {_g(a)} is not positive: a black channel, "
                                         "sigma_s = sigma_a = 0" + ("" if by_power else
                                                                    ", power 0")])
            phi[k] = f if by_power else 0.0
            out1[k] = out2[k] = 0.0
            continue
        if b <= 0:
            if not nearest:
                raise TargetError(f"channel {ch}: C2 = {_g(b)} must be > 0 (a beam never "
                                  "darkens to black at a finite distance)" + hint, "c2", k)
            said.append(f"C2 = {_g(b)} raised to {_g(a * ZERO_FLOOR)} ({ZERO_FLOOR:g} C1)")
            b = a * ZERO_FLOOR
        if b >= a and not nearest:
            raise TargetError(f"channel {ch}: C2 = {_g(b)} is not below C1 = {_g(a)}: a "
                              "physical medium needs C2 < C1 (light only dims along a beam)"
                              + hint, "c2", k)
        x, y = math.log(a), math.log(b)
        if by_power:
            st = (x - y) / d
            ss = a / f * _exp(st * z) if st > 0 else math.inf
            if ss > st * (1 + 1e-12):
                if not nearest:
                    need = a / st * _exp(st * z)
                    raise TargetError(
                        f"channel {ch}: with power {_g(f)} these colours need sigma_s = "
                        f"{_g(ss)} > sigma_t = {_g(st)} (albedo {_g(ss / st)} > 1): the beam "
                        "would be brighter than any medium makes it; give " +
                        (f"power >= {_g(need)}, or " if need <= _F32_MAX else "") +
                        "a darker C1" + hint, None, k)
                st = ss = _boundary(x, y, math.log(f), z, d)
                a = f * st * math.exp(-st * z)
                b = a * math.exp(-st * d)
                said.append(f"C1 {_g(t1[k])} -> {_g(a)}, C2 {_g(t2[k])} -> {_g(b)}: the "
                            f"nearest colours with power {_g(f)} and sigma_s <= sigma_t "
                            "(albedo 1)")
            sigma_t[k], sigma_s[k], phi[k] = st, ss, f
        else:
            drop = -math.log1p(-MIN_DROP)
            if x - y <= 0:
                x, y = (x + y + drop) / 2, (x + y - drop) / 2
                a, b = math.exp(x), math.exp(y)
                said.append(f"C1 {_g(t1[k])} -> {_g(a)}, C2 {_g(t2[k])} -> {_g(b)}: the "
                            f"nearest colours with C2 {MIN_DROP:.0%} below C1")
            st = (x - y) / d
            sigma_t[k], sigma_s[k] = st, f * st
            phi[k] = a / sigma_s[k] * _exp(st * z)
        out1[k], out2[k] = a, b
        notes[k] = "; ".join(said)
    for name, arr in (("sigma_s", sigma_s), ("sigma_t", sigma_t), ("power", phi)):
        bad = np.flatnonzero(~(np.abs(arr) <= _F32_MAX))
        if bad.size:
            k = int(bad[0])
            raise TargetError(f"channel {CHANNELS[k]}: the deduced {name} ({arr[k]:.3g}) is "
                              "beyond the renderer's float32 range: the colours' ratio, or "
                              "the eye distance against the canonical distance, is too large",
                              None, k)
    return Deduced(sigma_s, np.maximum(sigma_t - sigma_s, 0.0), phi, out1, out2, d, z,
                   6 if by_power else 7, (notes[0], notes[1], notes[2]))
