"""`compiled`: one way to compile a plain-float function with numba, for every kernel.

A kernel is written once as plain Python on floats and float arrays (it runs as it is, for
tests and where numba is missing) and compiled by `compiled` into a nopython, cached
version with the same arithmetic (IEEE, no fast-math), so both give the same numbers.

numba's disk cache checks only the stamp of the compiled function's own file, not of the
functions it calls from other files (numba's documented limitation), so `compiled` names
each copy after a fingerprint of the code it calls (`_fingerprint`): a changed dependency
gives a new name, hence a new cache entry, never a stale kernel.
"""

from __future__ import annotations

import hashlib
import types
from collections.abc import Callable
from typing import Any

import numpy as np

__all__ = ["compiled", "freeze"]


def compiled(f: Callable[..., Any], **deps: Callable[..., Any]) -> Callable[..., Any]:
    """`f` compiled by numba (nopython, cache=True: compiled once per machine, then loaded
    from __pycache__), with the module globals named in `deps` (functions `f` calls)
    replaced by their compiled versions; `f` itself when numba is not installed."""
    try:  # imported here: numba takes 0.4 s to import, and only the simulators need it
        import numba
    except ImportError:  # pragma: no cover - numba is a dependency; kept for odd platforms
        return f
    copy = types.FunctionType(f.__code__, {**f.__globals__, **deps}, f.__name__, f.__defaults__)
    if deps:
        digest = hashlib.sha1(b"".join(_fingerprint(d) for _, d in sorted(deps.items())))
        copy.__qualname__ = f"{f.__qualname__}_{digest.hexdigest()[:12]}"
    return numba.njit(cache=True)(copy)


def _fingerprint(fn: Callable[..., Any]) -> bytes:
    """What a compiled dependency is made of: its name (a compiled copy's carries its own
    dependencies' fingerprint), its code (nested code included) and the plain constants among
    the globals it reads (numba freezes them into the kernel)."""
    py = getattr(fn, "py_func", fn)
    py = getattr(py, "_defn", py)  # a numba intrinsic: the function that generates it
    code = py.__code__
    consts = [
        repr((name, value))
        for name in code.co_names
        if isinstance(value := py.__globals__.get(name), int | float | bool | str | tuple)
    ]
    parts = [py.__qualname__.encode(), _code_bytes(code), *(c.encode() for c in consts)]
    return b"\0".join(parts)


def _code_bytes(code: types.CodeType) -> bytes:
    """The bytecode, names and constants of `code` and of the code nested in it (not marshal:
    its bytes depend on reference counts)."""
    consts = [
        _code_bytes(c) if isinstance(c, types.CodeType) else repr(c).encode()
        for c in code.co_consts
    ]
    return b"\1".join([code.co_code, repr(code.co_names).encode(), *consts])


def freeze(kernel: Callable[..., Any], *args: Any, outputs: int = 1) -> Callable[..., Any]:
    """`kernel` called on `args` (its first `outputs` are the arrays it writes) and on the
    same with every other array read-only, then kept from compiling again, so no tick ever
    compiles (seconds on a fresh machine: in flight, a stall that fires the failsafes).
    Calls whose arrays differ from `args` only in being read-only or writable use these two
    versions (numba converts writable to read-only); any other type raises TypeError at
    once. A plain function (numba missing) is returned as it is."""
    if not hasattr(kernel, "disable_compile"):
        return kernel
    kernel(*args)
    kernel(*(_readonly(a) if k >= outputs else a for k, a in enumerate(args)))
    kernel.disable_compile()
    return kernel


def _readonly(a: Any) -> Any:
    if not isinstance(a, np.ndarray):
        return a
    b = a.copy()
    b.flags.writeable = False
    return b
