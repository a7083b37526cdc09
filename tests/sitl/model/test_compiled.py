"""`sitl.model.compiled.compiled`: a kernel's cache entry changes with the code it calls."""

from __future__ import annotations

import math

from sitl.model.compiled import compiled


def _half(x: float) -> float:
    return 0.5 * x


def _third(x: float) -> float:
    return x / 3.0


def _scaled(x: float) -> float:
    return _half(x) + 1.0


def test_kernel_equals_its_plain_function():
    kernel = compiled(_scaled, _half=compiled(_half))
    for x in (0.0, 1.0, -2.5, 1e300, math.pi):
        assert kernel(x) == _scaled(x)


def test_the_cache_name_follows_the_dependency_code():
    """numba's cache checks only the kernel's own file: the name carries its dependencies'
    fingerprint, so a changed dependency cannot load a stale kernel."""
    a = compiled(_scaled, _half=compiled(_half)).py_func.__qualname__
    b = compiled(_scaled, _half=compiled(_half)).py_func.__qualname__
    c = compiled(_scaled, _half=compiled(_third)).py_func.__qualname__
    assert a == b != c
    assert a.startswith("_scaled_")
    assert compiled(_half).py_func.__qualname__ == "_half"
    assert compiled(_scaled, _half=compiled(_third))(3.0) == 2.0


def test_the_cache_name_is_the_same_in_a_new_process():
    """Otherwise every process would compile again."""
    import subprocess
    import sys

    from sitl.model.rigid import compiled_step

    code = "from sitl.model.rigid import compiled_step; print(compiled_step().py_func.__qualname__)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == compiled_step().py_func.__qualname__
