"""The kernel machinery: every equation of the hot path is one plain-float function, compiled.

Flight (estimator, laws, actuation), the simulators (plants, vehicles, mocap truth) and the
replay all run the same compiled code, so they agree without a second implementation to keep
equal. The convention for a kernel (docs/architecture.md, "Kernels"):

- It is plain Python on floats, ints and float64 arrays: loops, ``math`` functions, tuples,
  ``np.empty``; no Python objects. Uncompiled it runs as it is: ``uncompiled(kernel)`` for a
  test, ``NUMBA_DISABLE_JIT=1`` for a debugger (then `compiled` returns plain Python).
- Its constants are packed once into a float64 array by a ``*_constants(params)`` function
  and unpacked by name in the kernel's first line (``g, m, k = c[:3]``), in the packing
  function's order.
- Its builder, ``compiled_<name>()`` under ``functools.cache``, is `compiled` with every
  function it calls named as a dependency; a per-tick kernel is also `freeze`-d on example
  arguments, so it compiles (or loads numba's disk cache) when it is built, never mid-run.
- The structured API (dataclasses, batches) is a thin wrapper that packs arrays, calls the
  compiled kernel and unpacks; the kernel is the only place of the equation.
- Tests compare the compiled kernel with its uncompiled self (`uncompiled`) to a stated
  tolerance: the arithmetic is the same IEEE operations (no fast-math), but the C library's
  ``hypot``, ``pow``, ``exp``, ``sin`` ... may differ from CPython's in the last bit.

numba's disk cache checks only the stamp of the compiled function's own file, not of the
functions it calls from other files (numba's documented limitation), so `compiled` names each
copy after a fingerprint of the code it calls (`_fingerprint`): a changed dependency gives a
new name, hence a new cache entry, never a stale kernel.

This module is imported by the flight and the simulators alike; numba itself is imported
only when the first kernel is built (it takes 0.4 s).
"""

from __future__ import annotations

import hashlib
import types
from collections.abc import Callable
from typing import Any, TypeVar

import numpy as np

__all__ = ["FrozenKernel", "bound", "compiled", "freeze", "uncompiled", "uncompiled_if"]

_FLOAT64 = np.dtype(np.float64)
KernelSet = TypeVar("KernelSet", bound=tuple[Any, ...])


def bound(f: Callable[..., Any], **deps: Callable[..., Any]) -> Callable[..., Any]:
    """A copy of `f` whose module globals named in `deps` (functions `f` calls) are the
    given functions instead, as plain Python (what `compiled` compiles)."""
    copy = types.FunctionType(f.__code__, {**f.__globals__, **deps}, f.__name__, f.__defaults__)
    copy.__qualname__ = f.__qualname__
    return copy


def compiled(f: Callable[..., Any], **deps: Callable[..., Any]) -> Callable[..., Any]:
    """`f` compiled by numba (nopython, cache=True: compiled once per machine, then loaded
    from __pycache__), with the module globals named in `deps` (functions `f` calls)
    replaced by their compiled versions (`bound`). With NUMBA_DISABLE_JIT=1 (or without
    numba) that copy of `f` as plain Python."""
    copy = bound(f, **deps)
    if deps:
        digest = hashlib.sha1(b"".join(_fingerprint(d) for _, d in sorted(deps.items())))
        copy.__qualname__ = f"{f.__qualname__}_{digest.hexdigest()[:12]}"
    try:  # imported here: numba takes 0.4 s to import, and only the kernels need it
        import numba
    except ImportError:  # pragma: no cover - numba is a dependency; kept for odd platforms
        return copy
    return numba.njit(cache=True)(copy)  # the copy itself when NUMBA_DISABLE_JIT=1


def uncompiled_if(kernels: KernelSet, plain: bool) -> KernelSet:
    """A set of kernels as it is, or (`plain`) each one's `uncompiled` self."""
    if plain:
        return tuple(uncompiled(k) for k in kernels)  # type: ignore[return-value]
    return kernels


def uncompiled(kernel: Callable[..., Any]) -> Callable[..., Any]:
    """The plain-Python function of a `compiled` (or `freeze`-d) kernel with every compiled
    function it calls replaced, in turn, by its plain Python: the kernel's uncompiled self,
    numba's ``py_func`` all the way down (what tests compare the compiled kernel with)."""
    if isinstance(kernel, FrozenKernel):
        kernel = kernel.dispatcher
    py = getattr(kernel, "py_func", kernel)
    names = _called_names(py.__code__)
    plain = {
        name: uncompiled(v)
        for name in names
        if callable(v := py.__globals__.get(name)) and _is_kernel(v)
    }
    return bound(py, **plain) if plain else py


def _is_kernel(v: Any) -> bool:
    return hasattr(v, "py_func") or isinstance(v, FrozenKernel)


def _called_names(code: types.CodeType) -> set[str]:
    names = set(code.co_names)
    for c in code.co_consts:
        if isinstance(c, types.CodeType):
            names |= _called_names(c)
    return names


def _fingerprint(fn: Callable[..., Any]) -> bytes:
    """What a compiled dependency is made of: its name (a compiled copy's carries its own
    dependencies' fingerprint), its code (nested code included) and the plain constants among
    the globals it reads (numba freezes them into the kernel)."""
    py = getattr(fn, "py_func", fn)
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


class FrozenKernel:
    """A compiled kernel that compiles no more (`freeze`), with the one rule for inputs of an
    unexpected kind: called on its arguments as they are; when they match none of its
    compiled versions (lists, float32, non-contiguous views), every input array after the
    outputs is converted to a contiguous float64 array and the call is made again. The
    numbers are those of the converted inputs; a tick pays nothing for the rule (the first
    call succeeds), an odd caller pays one failed dispatch (about 0.15 ms)."""

    __slots__ = ("_outputs", "dispatcher")

    def __init__(self, dispatcher: Any, outputs: int) -> None:
        self.dispatcher = dispatcher
        self._outputs = outputs

    @property
    def py_func(self) -> Callable[..., Any]:
        """The kernel's own plain Python (calling its compiled dependencies)."""
        return self.dispatcher.py_func  # type: ignore[no-any-return]

    def __call__(self, *args: Any) -> Any:
        try:
            return self.dispatcher(*args)
        except TypeError:
            k = self._outputs
            return self.dispatcher(*args[:k], *(_float64(a) for a in args[k:]))


def _float64(a: Any) -> Any:
    """An array or sequence as a contiguous float64 array; a number as it is."""
    if isinstance(a, bool | int | float | np.integer | np.floating):
        return a
    return np.ascontiguousarray(a, dtype=_FLOAT64)


def freeze(kernel: Callable[..., Any], *args: Any, outputs: int = 1) -> Callable[..., Any]:
    """`kernel` called on `args` (its first `outputs` are the arrays it writes) and on the
    same with every other array read-only, then kept from compiling again, so no tick ever
    compiles (seconds on a fresh machine: in flight, a stall that fires the failsafes).
    Calls whose arrays differ from `args` only in being read-only or writable use these two
    versions (numba converts writable to read-only); other kinds follow `FrozenKernel`'s
    rule. A plain function (NUMBA_DISABLE_JIT=1) is returned as it is."""
    if not hasattr(kernel, "disable_compile"):
        return kernel
    kernel(*args)
    kernel(*(_readonly(a) if k >= outputs else a for k, a in enumerate(args)))
    kernel.disable_compile()
    return FrozenKernel(kernel, outputs)


def _readonly(a: Any) -> Any:
    if not isinstance(a, np.ndarray):
        return a
    b = a.copy()
    b.flags.writeable = False
    return b
