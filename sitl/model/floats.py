"""CPython's float functions that numba computes differently, as plain float code for kernels.

numba's ``math.hypot`` calls the C library's ``hypot``, which differs from CPython's in the
last bit for about 0.2 % of arguments; a kernel that must give the same numbers as the
Python code calls `hypot` here instead (compiled with it: ``compiled(f, _hypot=
compiled(hypot))``). Likewise write ``x ** 3.0``, not ``x ** 3``, in a kernel: numba
multiplies out an integer power, CPython calls ``pow``.
"""

from __future__ import annotations

import functools
import math
import sys
from collections.abc import Callable

from sitl.model.compiled import compiled

__all__ = ["compiled_hypot", "hypot"]

_T27 = 134217729.0  # 2**27 + 1, Veltkamp's splitting constant
_DBL_MIN = 2.2250738585072014e-308


def _hypot_311(x: float, y: float) -> float:
    """CPython 3.10/3.11 ``math.hypot(x, y)`` (Modules/mathmodule.c ``vector_norm``, n = 2):
    the scaled squares split in two halves, summed with compensation, one correction step."""
    x, y = abs(x), abs(y)
    if x != x or y != y:
        return math.inf if math.isinf(x) or math.isinf(y) else math.nan
    mx = x if x > y else y
    if math.isinf(mx):
        return mx
    if mx == 0.0:
        return mx
    max_e = math.frexp(mx)[1]
    csum = 1.0
    frac1 = frac2 = frac3 = 0.0
    if max_e >= -1023:
        scale = math.ldexp(1.0, -max_e)
        for v in (x, y):
            v *= scale
            t = v * _T27
            hi = t - (t - v)
            lo = v - hi
            v = hi * hi
            old = csum
            csum += v
            frac1 += (old - csum) + v
            v = 2.0 * hi * lo
            old = csum
            csum += v
            frac2 += (old - csum) + v
            frac3 += lo * lo
        h = math.sqrt(csum - 1.0 + (frac1 + frac2 + frac3))
        t = h * _T27
        hi = t - (t - h)
        lo = h - hi
        v = -hi * hi
        old = csum
        csum += v
        frac1 += (old - csum) + v
        v = -2.0 * hi * lo
        old = csum
        csum += v
        frac2 += (old - csum) + v
        v = -lo * lo
        old = csum
        csum += v
        frac3 += (old - csum) + v
        v = csum - 1.0 + (frac1 + frac2 + frac3)
        return (h + v / (2.0 * h)) / scale
    for v in (x, y):  # max_e < -1023: ldexp(1.0, -max_e) would overflow
        v /= mx
        v = v * v
        old = csum
        csum += v
        frac1 += (old - csum) + v
    return mx * math.sqrt(csum - 1.0 + frac1)


def _exact_product(a: float, b: float) -> tuple[float, float]:
    """a b as hi + lo exactly (Dekker's mul12; equal to CPython's fma-based dl_mul)."""
    p = a * b
    t = a * _T27
    ah = t - (t - a)
    al = a - ah
    t = b * _T27
    bh = t - (t - b)
    bl = b - bh
    return p, ((ah * bh - p) + ah * bl + al * bh) + al * bl


def _hypot_312(x: float, y: float) -> float:
    """CPython 3.12+ ``math.hypot(x, y)`` (``vector_norm`` with exact double-length squares
    and compensated sums, Ogita, Rump and Oishi's algorithms)."""
    x, y = abs(x), abs(y)
    if x != x or y != y:
        return math.inf if math.isinf(x) or math.isinf(y) else math.nan
    mx = x if x > y else y
    if math.isinf(mx):
        return mx
    if mx == 0.0:
        return mx
    factor = 1.0
    max_e = math.frexp(mx)[1]
    if max_e < -1023:  # ldexp(1.0, -max_e) would overflow: subnormals to normals first
        x, y, mx, factor = x / _DBL_MIN, y / _DBL_MIN, mx / _DBL_MIN, _DBL_MIN
        max_e = math.frexp(mx)[1]
    scale = math.ldexp(1.0, -max_e)
    csum = 1.0
    frac1 = frac2 = 0.0
    for v in (x, y):
        v *= scale
        hi, lo = _exact_product(v, v)
        s = csum + hi
        frac2 += (csum - s) + hi
        csum = s
        frac1 += lo
    h = math.sqrt(csum - 1.0 + (frac1 + frac2))
    hi, lo = _exact_product(-h, h)
    s = csum + hi
    frac2 += (csum - s) + hi
    csum = s
    frac1 += lo
    v = csum - 1.0 + (frac1 + frac2)
    h += v / (2.0 * h)
    return factor * (h / scale)


hypot = _hypot_311 if sys.version_info < (3, 12) else _hypot_312
"""``math.hypot(x, y)`` of the running CPython, bit for bit, in plain float arithmetic."""


@functools.cache
def compiled_hypot() -> Callable[[float, float], float]:
    """`hypot` compiled (`sitl.model.compiled.compiled`), for a kernel's ``deps``."""
    return compiled(hypot, _exact_product=compiled(_exact_product))
