"""The film's reconstruction filter, Mitsuba 3's conventions: ``box`` (radius 1/2 pixel)
and ``gaussian`` (``stddev`` 0.5 pixel, radius 4 stddev, ``exp(-x^2 / 2 s^2)`` less its
value at the radius); ``point`` is one ray through each pixel centre, unfiltered.

A filtered pixel is ``sum w(x_j - c) L(x_j) / sum w(x_j - c)`` over sub-pixel samples
``x_j`` inside the image: the render traces ``samples`` x ``samples`` stratified sub-pixel
centres per pixel (a camera of ``samples`` times the resolution, the same view) and
``develop`` weights them by the separable filter.  As in Mitsuba (``sample_border``
off) only samples inside the image count, so border pixels are normalised by the weight
that falls inside it.
"""
from __future__ import annotations

import math

import numpy as np

from ..base.diagnostics import BeamslError

FILTERS = ("point", "box", "gaussian")
MAX_SAMPLES = 16  # sub-pixel samples per pixel side
# sub-samples per pixel side when not given: the Gaussian is smooth, so 2 x 2 per pixel
# reproduce its integral to ~1e-8 on band-limited images; the box's edges need more
DEFAULT_SAMPLES = {"point": 1, "box": 4, "gaussian": 2}


def filter_radius(kind: str, stddev: float = 0.5) -> float:
    """The filter's support radius in pixels (0 for ``point``)."""
    return {"point": 0.0, "box": 0.5, "gaussian": 4.0 * stddev}[kind]


def filter_eval(kind: str, x: np.ndarray, stddev: float = 0.5) -> np.ndarray:
    """The 1D filter at offsets ``x`` (pixels) from the pixel centre, as Mitsuba 3 has it."""
    x = np.asarray(x, dtype=np.float64)
    if kind == "box":
        return (np.abs(x) < 0.5).astype(np.float64)
    if kind == "gaussian":
        alpha = -0.5 / (stddev * stddev)
        return np.maximum(0.0, np.exp(alpha * x * x) - math.exp(alpha * (4.0 * stddev) ** 2))
    raise BeamslError(f"unknown pixel filter {kind!r} (choose from {', '.join(FILTERS)})")


def check_filter(kind: object, stddev: object, samples: object) -> tuple[str, float, int]:
    """The filter options checked: ``(kind, stddev, samples)`` with ``samples`` filled in
    from DEFAULT_SAMPLES when None; BeamslError naming the option otherwise."""
    if not isinstance(kind, str) or kind not in FILTERS:
        raise BeamslError(f"'filter' must be one of {', '.join(FILTERS)}, got {kind!r}")
    if isinstance(stddev, bool) or not isinstance(stddev, (int, float, np.integer, np.floating)) \
            or not (0.05 <= float(stddev) <= 8.0):
        raise BeamslError(f"'filter_stddev' must be a number of pixels in [0.05, 8], "
                          f"got {stddev!r}")
    if samples is None:
        samples = DEFAULT_SAMPLES[kind]
    if isinstance(samples, (bool, np.bool_)) or not isinstance(samples, (int, np.integer)) \
            or not 1 <= int(samples) <= MAX_SAMPLES:
        raise BeamslError(f"'samples' (sub-pixel samples per pixel side) must be a whole "
                          f"number in 1..{MAX_SAMPLES}, got {samples!r}")
    if kind == "point" and int(samples) != 1:
        raise BeamslError(f"'samples' is {samples} but filter 'point' traces one ray per "
                          "pixel: choose 'box' or 'gaussian' to supersample")
    return kind, float(stddev), int(samples)


def sub_taps(kind: str, stddev: float, samples: int) -> tuple[np.ndarray, np.ndarray]:
    """The 1D taps of a pixel: sub-sample index offsets ``t`` (sub-sample ``s i + t`` of
    pixel ``i``) with non-zero weight, and their weights (not normalised)."""
    reach = int(math.ceil(filter_radius(kind, stddev) * samples)) + samples
    t = np.arange(-reach, reach + 1)
    x = (t + 0.5) / samples - 0.5  # sub-sample centre minus pixel centre, in pixels
    w = filter_eval(kind, x, stddev)
    keep = w > 0.0
    return t[keep], w[keep]


def _filter_axis(image: np.ndarray, axis: int, n_out: int, taps: np.ndarray,
                 weights: np.ndarray, samples: int) -> tuple[np.ndarray, np.ndarray]:
    """Weighted sums along ``axis`` (of ``n_out * samples`` sub-samples) for each output
    pixel, and the sum of the weights that fell inside the image."""
    n_in = image.shape[axis]
    moved = np.moveaxis(image, axis, 0)
    out = np.zeros((n_out,) + moved.shape[1:], dtype=np.float64)
    norm = np.zeros(n_out, dtype=np.float64)
    base = np.arange(n_out) * samples
    for t, w in zip(taps, weights):
        j = base + t
        ok = (j >= 0) & (j < n_in)
        out[ok] += w * moved[j[ok]]
        norm[ok] += w
    return np.moveaxis(out, 0, axis), norm


def develop(sub_image: np.ndarray, width: int, height: int, kind: str, stddev: float,
            samples: int) -> np.ndarray:
    """The filtered (height, width, C) image from the (height * samples, width * samples,
    C) image of sub-pixel samples, in float64."""
    if kind == "point":
        return np.asarray(sub_image, dtype=np.float64)
    taps, weights = sub_taps(kind, stddev, samples)
    rows, ny = _filter_axis(np.asarray(sub_image, dtype=np.float64), 0, height, taps, weights,
                            samples)
    both, nx = _filter_axis(rows, 1, width, taps, weights, samples)
    return both / (ny[:, None, None] * nx[None, :, None])


def pixel_weights(kind: str, stddev: float, samples: int, n_pixels: int) -> np.ndarray:
    """(n_pixels, n_pixels * samples) matrix of one axis's normalised sub-sample weights:
    ``develop`` is ``Wy @ L @ Wx.T`` with these (for tests and references)."""
    taps, weights = sub_taps(kind, stddev, samples)
    m = np.zeros((n_pixels, n_pixels * samples))
    for i in range(n_pixels):
        j = i * samples + taps
        ok = (j >= 0) & (j < m.shape[1])
        m[i, j[ok]] = weights[ok]
    return m / m.sum(axis=1, keepdims=True)
