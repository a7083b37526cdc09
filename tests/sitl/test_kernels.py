"""The kernel machinery (sitl/kernels.py): a kernel's cache entry changes with the code it
calls, its uncompiled self, the rule for other kinds of input, and the package with numba's
JIT off."""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np

from sitl.kernels import FrozenKernel, compiled, freeze, uncompiled


def _half(x: float) -> float:
    return 0.5 * x


def _third(x: float) -> float:
    return x / 3.0


def _scaled(x: float) -> float:
    return _half(x) + 1.0


def test_kernel_equals_its_uncompiled_self():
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


def _sum3(a: np.ndarray) -> float:
    return a[0] + a[1] + a[2]


def _total(out: np.ndarray, a: np.ndarray, b: np.ndarray) -> None:
    out[0] = _sum3(a) + _sum3(b)


def test_uncompiled_is_the_plain_python_all_the_way_down():
    kernel = compiled(_total, _sum3=compiled(_sum3))
    plain = uncompiled(kernel)
    assert not hasattr(plain, "py_func") and not hasattr(plain.__globals__["_sum3"], "py_func")
    a, b = np.array([1.0, 2.0, 3.0]), np.array([0.5, 0.25, 0.125])
    out, want = np.zeros(1), np.zeros(1)
    kernel(out, a, b)
    plain(want, a, b)
    assert out[0] == want[0] == 6.875


def test_a_frozen_kernel_never_compiles_and_converts_other_kinds_of_input():
    """The one rule for an unexpected kind of array: converted to contiguous float64 first,
    the same numbers as that array; read-only arrays have their own compiled version; the
    kernel compiles nothing after `freeze`."""
    kernel = freeze(compiled(_total, _sum3=compiled(_sum3)), np.zeros(1), np.ones(3), np.ones(3))
    assert isinstance(kernel, FrozenKernel)
    signatures = len(kernel.dispatcher.signatures)
    a = np.array([1.0, 2.0, 3.0])
    readonly = a.copy()
    readonly.flags.writeable = False
    strided = np.repeat(a, 2)[::2]
    for kind in (a, readonly, strided, a.tolist(), tuple(a.tolist()), a.astype(np.float32)):
        out = np.zeros(1)
        kernel(out, kind, a)
        assert out[0] == 12.0
    assert len(kernel.dispatcher.signatures) == signatures  # nothing compiled


def test_the_package_runs_with_numba_jit_off(tmp_path: Path):
    """NUMBA_DISABLE_JIT=1 (for a debugger): every kernel runs as plain Python, and a short
    simulation prints the table it prints compiled (the same operations; its printed digits)."""
    import subprocess
    import sys

    def table(env: dict[str, str], name: str) -> list[str]:
        cmd = [sys.executable, "-m", "groundstation", "sim", "--duration", "2"]
        cmd += ["--log", str(tmp_path / name)]
        out = subprocess.run(cmd, env=env, cwd=tmp_path, capture_output=True, text=True)
        assert out.returncode == 0, out.stderr[-2000:]
        return [line for line in out.stdout.splitlines() if line.lstrip().startswith("0.0-")]

    env = {k: v for k, v in os.environ.items() if k != "NUMBA_DISABLE_JIT"}
    plain = table({**env, "NUMBA_DISABLE_JIT": "1"}, "plain.mcap")
    assert len(plain) == 1 and plain == table(env, "compiled.mcap")
