"""Unit-hypercube sample sets for emitting photons: scrambled Sobol' points, or independent
uniform numbers, deterministic for a given (n, dims, seed, sampler).

Sobol' points come from SciPy (imported only when asked for).  Their balance holds for
every power-of-two prefix, so a request for ``n`` points draws the next power of two and
keeps the first ``n``: still a prefix of one scrambled sequence, so its error falls as
quickly as the sequence's own (docs/lights.md measures it).
"""
from __future__ import annotations

import inspect

import numpy as np

from ..base.diagnostics import BeamslError
from ..base.values import shown
from ..renderer.budget import check_allocation

SAMPLERS = ("sobol", "random")
SOBOL_MAX_POINTS = 2 ** 30  # SciPy's Sobol' engine has 30 bits
SOBOL_MAX_DIMS = 21201  # the direction numbers SciPy ships (Joe and Kuo)


def check_int(value: object, field: str, lo: int, hi: int | None, where: str | None) -> int:
    """``value`` as an int in lo..hi (no upper bound with None); bools are refused."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)) \
            or value < lo or (hi is not None and value > hi):
        span = f">= {lo}" if hi is None else f"in {lo}..{hi}"
        raise BeamslError(f"'{field}' must be an integer {span}, got {shown(value)}", where)
    return int(value)


def _sobol_engine(dims: int, rng: np.random.Generator) -> object:
    try:
        from scipy.stats import qmc
    except ImportError:
        raise BeamslError("sampler 'sobol' needs SciPy (pip install scipy), or use sampler "
                          "'random'", "sampler") from None
    # SciPy 1.15 renamed 'seed' to 'rng'; a Generator means the same to both.
    key = "rng" if "rng" in inspect.signature(qmc.Sobol).parameters else "seed"
    return qmc.Sobol(d=dims, scramble=True, **{key: rng})


def check_seed_sampler(seed: object, sampler: object, where: str) -> None:
    """Refuse a seed that is not an integer >= 0 or a sampler not in SAMPLERS."""
    if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)) \
            or seed < 0:
        raise BeamslError(f"'seed' must be an integer >= 0, got {shown(seed)}", where)
    if not isinstance(sampler, str) or sampler not in SAMPLERS:
        raise BeamslError(f"'sampler' must be one of {', '.join(SAMPLERS)}, got "
                          f"{shown(sampler)}", where)


def unit_samples(n: int, dims: int, seed: int, sampler: str = "sobol") -> np.ndarray:
    """``n`` points (n, dims) float64 in [0, 1)^dims.

    ``"sobol"``: the first ``n`` points of a scrambled Sobol' sequence (Owen-type linear
    matrix scramble and digital shift) drawn from ``seed``; ``"random"``: NumPy's
    ``default_rng(seed)``.  The same arguments always give the same points.
    """
    where = "unit_samples"
    if not isinstance(sampler, str) or sampler not in SAMPLERS:
        raise BeamslError(f"'sampler' must be one of {', '.join(SAMPLERS)}, got "
                          f"{shown(sampler)}", where)
    n = check_int(n, "n", 0, SOBOL_MAX_POINTS if sampler == "sobol" else None, where)
    dims = check_int(dims, "dims", 1, SOBOL_MAX_DIMS if sampler == "sobol" else None, where)
    seed = check_int(seed, "seed", 0, None, where)
    check_allocation(16.0 * n * dims, f"'n': {n} x {dims} samples", where)
    rng = np.random.default_rng(seed)
    if n == 0:
        return np.zeros((0, dims))
    if sampler == "random":
        return rng.random((n, dims))
    engine = _sobol_engine(dims, rng)
    # points are 30-bit integers times 2**-30, so never 1.0
    points = engine.random_base2((n - 1).bit_length())  # type: ignore[attr-defined]
    return np.ascontiguousarray(points[:n], dtype=np.float64)
