"""The meaning of every operator and builtin, in float64 NumPy.

The reference interpreter and the constant folder both call these functions, so a
folded constant can never disagree with an interpreted one.  The OpenCL runtime
(``runtime/math.cl``) implements the same defined edge cases in float32:

- ``a / b`` and ``a % b`` are 0 where ``b == 0`` (OSL's convention).
- ``sqrt(x)`` and ``inversesqrt(x)`` are 0 for ``x <= 0`` (inversesqrt) / ``x < 0`` (sqrt).
- ``log(x)`` is ``log(max(x, FLT_MIN))``: about -87.3, never -inf or NaN.
- ``pow(x, y)``: 1 if ``y == 0``; 0 if ``x == 0``; 0 if ``x < 0`` and ``y`` is not an
  integer; the odd/even sign rule when it is.
- ``exp(x)`` saturates at ``exp(88)`` so it never overflows to infinity.
- ``acos``/``asin`` clamp their argument to [-1, 1]; ``atan2(0, 0) = 0``.
- ``normalize(0) = 0``; float-to-int conversion truncates and saturates, NaN gives 0.
- ``min``, ``max`` and ``clamp`` ignore a NaN operand (IEEE minNum/maxNum, OpenCL's
  ``fmin``/``fmax``), so the clamping edges above also map a NaN input to their bound:
  ``sqrt(NaN) = 0``, ``log(NaN) = log(FLT_MIN)``, ``exp(NaN) = exp(88)``,
  ``acos(NaN) = acos(-1)``; ``sign(NaN) = 0``.
- ints are 32-bit; ``/`` truncates toward zero, ``%`` takes the dividend's sign.
"""
from __future__ import annotations

import numpy as np

from .spline import spline
from .types import Type

FLT_MIN = 1.1754943508222875e-38
EXP_MAX_ARG = 88.0
INT_MIN, INT_MAX = -(2 ** 31), 2 ** 31 - 1
LUMA = (0.2126, 0.7152, 0.0722)


def _f(x) -> np.ndarray:
    return np.asarray(x, dtype=np.float64)


def _i(x) -> np.ndarray:
    return np.asarray(x).astype(np.int64)


def wrap_int(x) -> np.ndarray:
    """Reduce int64 results to 32-bit two's complement, as the kernel computes them."""
    x = np.asarray(x, dtype=np.int64)
    return ((x + 2 ** 31) % 2 ** 32 - 2 ** 31).astype(np.int64)


def to_int(x) -> np.ndarray:
    """float -> int: truncate toward zero, saturate, NaN -> 0 (OpenCL convert_int_sat)."""
    x = _f(x)
    with np.errstate(invalid="ignore"):
        t = np.trunc(np.nan_to_num(x, nan=0.0, posinf=INT_MAX, neginf=INT_MIN))
    return np.clip(t, INT_MIN, INT_MAX).astype(np.int64)


# ------------------------------------------------------------------ arithmetic

def fdiv(a, b) -> np.ndarray:
    a, b = _f(a), _f(b)
    with np.errstate(all="ignore"):
        return np.where(b == 0.0, 0.0, a / np.where(b == 0.0, 1.0, b))


def idiv(a, b) -> np.ndarray:
    a, b = _i(a), _i(b)
    safe = np.where(b == 0, 1, b)
    q = np.abs(a) // np.abs(safe) * np.sign(a) * np.sign(safe)
    return wrap_int(np.where(b == 0, 0, q))


def fmod_(a, b) -> np.ndarray:
    a, b = _f(a), _f(b)
    with np.errstate(all="ignore"):
        return np.where(b == 0.0, 0.0, np.fmod(a, np.where(b == 0.0, 1.0, b)))


def imod(a, b) -> np.ndarray:
    a, b = _i(a), _i(b)
    safe = np.where(b == 0, 1, b)
    return wrap_int(np.where(b == 0, 0, np.fmod(a, safe)))


def mod_(a, b) -> np.ndarray:
    """GLSL/OSL mod: a - b*floor(a/b) (computed exactly, from fmod); 0 where b == 0."""
    a, b = _f(a), _f(b)
    with np.errstate(all="ignore"):
        r = np.fmod(a, np.where(b == 0.0, 1.0, b))
        r = np.where((r != 0.0) & ((r < 0.0) != (b < 0.0)), r + b, r)
        return np.where(b == 0.0, 0.0, r)


def pow_(x, y) -> np.ndarray:
    x, y = _f(x), _f(y)
    with np.errstate(all="ignore"):
        is_int = np.floor(y) == y
        odd = is_int & (np.fmod(np.abs(y), 2.0) == 1.0)
        mag = np.power(np.abs(x), y)
        r = np.where(x < 0.0, np.where(is_int, np.where(odd, -mag, mag), 0.0), mag)
        r = np.where(x == 0.0, 0.0, r)
        return np.where(y == 0.0, 1.0, r)


def exp_(x) -> np.ndarray:
    return np.exp(np.fmin(_f(x), EXP_MAX_ARG))


def exp2_(x) -> np.ndarray:
    return np.exp2(np.fmin(_f(x), EXP_MAX_ARG / np.log(2.0)))


def log_(x) -> np.ndarray:
    return np.log(np.fmax(_f(x), FLT_MIN))


def log2_(x) -> np.ndarray:
    return np.log2(np.fmax(_f(x), FLT_MIN))


def log10_(x) -> np.ndarray:
    return np.log10(np.fmax(_f(x), FLT_MIN))


def sqrt_(x) -> np.ndarray:
    return np.sqrt(np.fmax(_f(x), 0.0))


def inversesqrt_(x) -> np.ndarray:
    x = _f(x)
    with np.errstate(all="ignore"):
        return np.where(x > 0.0, 1.0 / np.sqrt(np.where(x > 0.0, x, 1.0)), 0.0)


def acos_(x) -> np.ndarray:
    return np.arccos(clamp_(x, -1.0, 1.0))


def asin_(x) -> np.ndarray:
    return np.arcsin(clamp_(x, -1.0, 1.0))


def fract_(x) -> np.ndarray:
    x = _f(x)
    return x - np.floor(x)


def sign_(x) -> np.ndarray:
    x = _f(x)
    return np.where(np.isnan(x), 0.0, np.sign(x))


def round_(x) -> np.ndarray:
    """Round half away from zero, as C and OpenCL round() do."""
    x = _f(x)
    return np.sign(x) * np.floor(np.abs(x) + 0.5)


def clamp_(x, lo, hi) -> np.ndarray:
    return np.fmin(np.fmax(_f(x), _f(lo)), _f(hi))


def min_(a, b) -> np.ndarray:
    return np.fmin(_f(a), _f(b))


def max_(a, b) -> np.ndarray:
    return np.fmax(_f(a), _f(b))


def iabs(x) -> np.ndarray:
    """|x| in 32 bits: abs(INT_MIN) wraps to INT_MIN, as the kernel's bit pattern does."""
    return wrap_int(np.abs(_i(x)))


def iclamp(x, lo, hi) -> np.ndarray:
    return np.minimum(np.maximum(_i(x), _i(lo)), _i(hi))


def mix_(a, b, t) -> np.ndarray:
    a, b, t = _f(a), _f(b), _f(t)
    return a + (b - a) * t


def step_(edge, x) -> np.ndarray:
    return np.where(_f(x) < _f(edge), 0.0, 1.0)


def smoothstep_(e0, e1, x) -> np.ndarray:
    """Hermite step; where e0 == e1 it is step(e0, x)."""
    e0, e1, x = _f(e0), _f(e1), _f(x)
    t = clamp_(fdiv(x - e0, e1 - e0), 0.0, 1.0)
    s = t * t * (3.0 - 2.0 * t)
    return np.where(e0 == e1, step_(e0, x), s)


def atan2_(y, x) -> np.ndarray:
    return np.arctan2(_f(y), _f(x))


# ------------------------------------------------------------------ triples
# Triples are arrays whose leading axis has length 3.

def dot_(a, b) -> np.ndarray:
    a, b = _f(a), _f(b)
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def cross_(a, b) -> np.ndarray:
    a, b = _f(a), _f(b)
    return np.stack(np.broadcast_arrays(a[1] * b[2] - a[2] * b[1],
                                        a[2] * b[0] - a[0] * b[2],
                                        a[0] * b[1] - a[1] * b[0]))


def length_(a) -> np.ndarray:
    return np.sqrt(dot_(a, a))


def distance_(a, b) -> np.ndarray:
    return length_(_f(a) - _f(b))


def normalize_(a) -> np.ndarray:
    a = _f(a)
    n = length_(a)
    return fdiv(a, n)


def luminance_(c) -> np.ndarray:
    c = _f(c)
    return LUMA[0] * c[0] + LUMA[1] * c[1] + LUMA[2] * c[2]


def isnan_(x) -> np.ndarray:
    return np.isnan(_f(x))


def isinf_(x) -> np.ndarray:
    return np.isinf(_f(x))


def isfinite_(x) -> np.ndarray:
    return np.isfinite(_f(x))


# ------------------------------------------------------------------ scene resources

def tex_(texture, s) -> np.ndarray:
    """``tex(name, s)``, given the bound texture the name resolved to."""
    return _triple(np.moveaxis(np.asarray(texture.lookup(_f(s)), dtype=np.float64), -1, 0))


def spline_(basis: str, t, *knots) -> np.ndarray:
    return _spline_knots(basis, _f(t), [_f(k) for k in knots])


def spline_color(basis: str, t, *knots) -> np.ndarray:
    comps = [_f(k).reshape(3, -1) for k in knots]
    return _triple(np.stack([_spline_knots(basis, _f(t), [k[c] for k in comps])
                             for c in range(3)]))


def _triple(x: np.ndarray) -> np.ndarray:
    """A colour computed from uniform inputs has shape (3,); values are (3, 1) or (3, n)."""
    return x.reshape(3, 1) if x.ndim == 1 else x


def _spline_knots(basis: str, t: np.ndarray, knots: list[np.ndarray]) -> np.ndarray:
    """Evaluate a float spline; knots may be uniform (scalars) or vary per sample."""
    if all(np.ndim(k) == 0 or np.size(k) == 1 for k in knots):
        return np.asarray(spline(basis, t, [float(np.reshape(k, -1)[0]) for k in knots]))
    shape = np.broadcast_shapes(np.shape(t), *[np.shape(k) for k in knots])
    tb = np.broadcast_to(t, shape).reshape(-1)
    kb = np.stack([np.broadcast_to(k, shape).reshape(-1) for k in knots])
    out = np.empty(tb.shape)
    for i in range(tb.size):  # per-sample knots are rare; correctness over speed here
        out[i] = spline(basis, tb[i:i + 1], kb[:, i])[0]
    return out.reshape(shape)


# ------------------------------------------------------------------ conversions

def promote(value, src, dst):
    """Convert a value of type ``src`` to type ``dst`` (implicit or constructor)."""
    if src == dst:
        return value
    if dst == Type.BOOL:
        return np.asarray(value) != 0
    if dst == Type.INT:
        if src == Type.BOOL:
            return np.asarray(value).astype(np.int64)
        return to_int(value)
    if dst == Type.FLOAT:
        if src.is_triple:  # float(color): first component, as constructors define it
            return _f(value)[0]
        return _f(value)
    if dst.is_triple:
        if src.is_triple:
            return _f(value)
        x = _f(value)
        if x.ndim == 0:
            x = x.reshape(1)
        return np.broadcast_to(x, (3,) + x.shape)
    raise TypeError(f"no conversion from {src} to {dst}")


# Operators (the table is ``ops``): ``t`` is the type both operands have after the
# checker's conversions (for && and || and unary !, the left/only operand's type).

def add(t, a, b) -> np.ndarray:
    return wrap_int(_i(a) + _i(b)) if t == Type.INT else _f(a) + _f(b)


def sub(t, a, b) -> np.ndarray:
    return wrap_int(_i(a) - _i(b)) if t == Type.INT else _f(a) - _f(b)


def mul(t, a, b) -> np.ndarray:
    return wrap_int(_i(a) * _i(b)) if t == Type.INT else _f(a) * _f(b)


def div(t, a, b) -> np.ndarray:
    return idiv(a, b) if t == Type.INT else fdiv(a, b)


def rem(t, a, b) -> np.ndarray:
    return imod(a, b) if t == Type.INT else fmod_(a, b)


def power(t, a, b) -> np.ndarray:
    return pow_(a, b)


def eq(t, a, b) -> np.ndarray:
    """Equal; triples are equal when every component is."""
    same = np.asarray(a) == np.asarray(b)
    return same[0] & same[1] & same[2] if t.is_triple else same


def ne(t, a, b) -> np.ndarray:
    return ~eq(t, a, b)


def lt(t, a, b) -> np.ndarray:
    return np.less(a, b)


def le(t, a, b) -> np.ndarray:
    return np.less_equal(a, b)


def gt(t, a, b) -> np.ndarray:
    return np.greater(a, b)


def ge(t, a, b) -> np.ndarray:
    return np.greater_equal(a, b)


def and_(t, a, b) -> np.ndarray:
    return (np.asarray(a) != 0) & (np.asarray(b) != 0)


def or_(t, a, b) -> np.ndarray:
    return (np.asarray(a) != 0) | (np.asarray(b) != 0)


def neg(t, a) -> np.ndarray:
    return wrap_int(-_i(a)) if t == Type.INT else -_f(a)


def pos(t, a):
    return a


def not_(t, a) -> np.ndarray:
    return ~(np.asarray(a) != 0)
