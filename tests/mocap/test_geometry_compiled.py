"""mocap.geometry's plain-float helpers compiled with numba (as the kernels that call them
compile them, `sitl.kernels.compiled`) against the same helpers run as Python: the same IEEE
operations; sin, cos, atan2, asin and the C library's hypot (CPython has its own) may differ
in the last bit, so 1e-15 absolute on unit quaternions and angles (a few ulps)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mocap import geometry as g
from sitl.kernels import compiled


def _unit(v: np.ndarray) -> tuple[float, ...]:
    return tuple((v / np.linalg.norm(v)).tolist())


def _cases(rng: np.random.Generator) -> dict[str, tuple]:
    q = _unit(rng.normal(size=4))
    x = np.array(_unit(rng.normal(size=3)))
    z = np.cross(x, rng.normal(size=3))
    return {
        "quat_axis": (q, int(rng.integers(3)), float(rng.choice([1.0, -1.0]))),
        "yaw_of_quat": (q,),
        "heading": (tuple(rng.normal(size=3).tolist()),),
        "rotate_z": (tuple(rng.normal(size=3).tolist()), float(rng.uniform(-4, 4))),
        "quat_from_yaw": (float(rng.uniform(-4, 4)),),
        "quat_from_axes_xz": (tuple(x.tolist()), _unit(z)),
        "quat_of_axis": (_unit(rng.normal(size=3)),),
        "quat_from_z_heading": (
            _unit(rng.normal(size=3) + np.array([0.0, 0.0, 2.0])),
            float(rng.uniform(-4, 4)),
        ),
        "quat_multiply": (q, _unit(rng.normal(size=4))),
        "quat_from_rotvec": tuple((rng.normal(size=3) * rng.choice([1.0, 1e-13])).tolist()),
        "ned_euler": (q,),
    }


@pytest.mark.parametrize("name", sorted(_cases(np.random.default_rng(0))))
def test_compiled_helper_equals_plain(name: str) -> None:
    f = getattr(g, name)
    shepperd = compiled(g.shepperd)
    kernels = {
        "shepperd": shepperd,
        "quat_from_axes_xz": compiled(g.quat_from_axes_xz, shepperd=shepperd),
    }
    c = compiled(f, **{k: v for k, v in kernels.items() if k in f.__code__.co_names})
    rng = np.random.default_rng(1)
    for _ in range(200):
        args = _cases(rng)[name]
        np.testing.assert_allclose(c(*args), f(*args), rtol=1e-15, atol=2e-15, err_msg=str(args))
    assert math.isfinite(np.sum(f(*_cases(rng)[name])))
