"""sitl/model/floats.py: CPython's hypot in plain float code, bit for bit, plain and compiled."""

from __future__ import annotations

import math

import numpy as np

from sitl.model.floats import compiled_hypot, hypot

EDGES = [
    (0.0, 0.0),
    (-0.0, 0.0),
    (3.0, 4.0),
    (0.0, -2.0),
    (math.inf, math.nan),
    (math.nan, -math.inf),
    (math.nan, 1.0),
    (5e-324, 5e-324),
    (2.2250738585072014e-308, 1e-320),
    (1e308, 1e308),
    (1e-300, 1e300),
]


def _pairs(n: int, seed: int) -> list[tuple[float, float]]:
    """Normals over many magnitudes (unequal scales, subnormals) plus the edge cases."""
    rng = np.random.default_rng(seed)
    e = rng.choice([0, 0, 0, -3, 3, -300, 300, -1030, -1070], n)
    x = rng.standard_normal(n) * np.exp2(e)
    y = rng.standard_normal(n) * np.exp2(e + rng.integers(-60, 61, n) * (rng.random(n) < 0.5))
    return EDGES + list(zip(x.tolist(), y.tolist(), strict=True))


def _same(a: float, b: float) -> bool:
    return a == b or (math.isnan(a) and math.isnan(b))


def test_hypot_is_the_interpreters_math_hypot_bit_for_bit():
    assert all(_same(hypot(x, y), math.hypot(x, y)) for x, y in _pairs(50_000, 1))


def test_compiled_hypot_is_math_hypot_where_numbas_is_not():
    """numba's own math.hypot (the C library's) differs from CPython's in the last bit for
    some of these; the compiled port does not."""
    h = compiled_hypot()
    assert all(_same(h(x, y), math.hypot(x, y)) for x, y in _pairs(200_000, 2))
