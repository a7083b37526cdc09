"""`compiled`: one way to compile a plain-float function with numba, for every kernel.

A kernel is written once as plain Python on floats and float arrays (it runs as it is, for
tests and where numba is missing) and compiled by `compiled` into a nopython, cached
version with the same arithmetic (IEEE, no fast-math), so both give the same numbers.
"""

from __future__ import annotations

import types
from collections.abc import Callable
from typing import Any

__all__ = ["compiled"]


def compiled(f: Callable[..., Any], **deps: Callable[..., Any]) -> Callable[..., Any]:
    """`f` compiled by numba (nopython, cache=True: compiled once per machine, then loaded
    from __pycache__), with the module globals named in `deps` (functions `f` calls)
    replaced by their compiled versions; `f` itself when numba is not installed."""
    try:  # imported here: numba takes 0.4 s to import, and only the simulators need it
        import numba
    except ImportError:  # pragma: no cover - numba is a dependency; kept for odd platforms
        return f
    copy = types.FunctionType(f.__code__, {**f.__globals__, **deps}, f.__name__, f.__defaults__)
    return numba.njit(cache=True)(copy)
