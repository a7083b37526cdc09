"""The law's and the actuation's kernels: compiled against their uncompiled selves, and the
public API against recorded numbers.

The numba kernel against the same function run as Python (`sitl.kernels.uncompiled`), over
thousands of random states: the same IEEE operations, so the law's numbers to `SELF_RTOL`
and the PWM equal (at a tilt limit, where only hypot's last bit decides, within 1 us); the
public API (`PidLaw.step`, `Actuation.command`) against the recorded outputs of the same
seeded states (tests/data/kernel_golden.npz; run this module as a script to write it again
after a change of the law that is meant): the law's numbers to `LAW_RTOL`, the PWM equal.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from groundstation.control import actuation as act_mod
from groundstation.control import pid_law as law_mod
from groundstation.control.actuation import Actuation, force_to_channels
from groundstation.control.estimator import compiled_estimate
from groundstation.control.pid_law import (
    EXPERIMENT_GAINS,
    EXPERIMENT_SATURATION,
    LawModel,
    PidGains,
    PidLaw,
    PidSaturation,
    PidState,
)
from groundstation.control.setpoints import SetpointRate
from groundstation.pipeline import PidController
from groundstation.signals import Setpoint, SystemState
from sitl.kernels import FrozenKernel, uncompiled
from sitl.model.arducopter import ArduCopterParams, RcChannelMap, default_arducopter_params

GOLDEN = Path(__file__).resolve().parents[2] / "data" / "kernel_golden.npz"
# The law is a fixed sequence of IEEE operations, but sqrt, tanh, sin and cos come from libm
# and LLVM, whose last bits may move between releases: 1e-9 relative (a nanonewton on a 15 N
# force) is a million of those bits and far below any physical meaning. PWM are integers:
# equal, as the actuation rounds once at the end.
LAW_RTOL, LAW_ATOL = 1e-9, 1e-12
# Compiled and uncompiled run the same operations with the same libm (CPython's math.sqrt and
# numba's are both correctly rounded): 1e-12 relative is a library's last bit, not a formula.
SELF_RTOL, SELF_ATOL = 1e-12, 1e-15
GOLDEN_CASES = 1000


def _laws() -> list[PidLaw]:
    paper = LawModel(9.81, (1.442, 1.442), (1.4, 1.4), (1.0, -1.0), 0.0)
    uneven = LawModel(9.81, (1.3, 1.6), (1.2, 1.5), (1.2, -0.8), 0.3)
    damped = PidGains(EXPERIMENT_GAINS.kp, EXPERIMENT_GAINS.kd, EXPERIMENT_GAINS.ki_z, k_psi=0.8)
    return [
        PidLaw(EXPERIMENT_GAINS, EXPERIMENT_SATURATION, paper),
        PidLaw(damped, EXPERIMENT_SATURATION, uneven, integrand_bound=0.3),
        PidLaw(
            PidGains((1.5, 2.5, 0.7), (1.9, 1.1, 2.0), 0.0, k_psi=2.5),
            PidSaturation((0.4, 2.0, 0.3), (0.7, 0.2, 1.5), 3.0),
            uneven,
            windup_fraction=0.5,
        ),
    ]


def _law_cases(n: int, seed: int = 11) -> list[tuple]:
    """(law index, state, x, sp, dt, integrate, rate): uniform draws only (their stream is
    stable across numpy versions); now and then a NaN, a frozen integral, an invalid x."""
    rng = np.random.default_rng(seed)
    u = rng.uniform
    cases = []
    for k in range(n):
        yaw = u(-math.pi, math.pi)
        n_star = u(0.2, 2.0) * np.array([math.cos(yaw), math.sin(yaw), 0.0])
        sp = Setpoint(u(0, 1), u(-2, 2, 3), n_star)
        n_bar = u(-1, 1, 3)
        p_uav = u(-3, 3, (2, 3))
        if k % 53 == 7:
            p_uav[k % 2, 2] = math.nan
        x = SystemState(
            u(0, 100), u(0, 100), u(-2, 2, 3), u(-2, 2, 3), n_bar / np.linalg.norm(n_bar),
            u(-3, 3, 3), p_uav, u(-3, 3, (2, 3)), u(-4, 4, 2), u(-1, 1, (2, 3)),
            valid=k % 17 != 3,
        )  # fmt: skip
        rate = SetpointRate(sp.t, u(-1, 1, 3), u(-1, 1, 3)) if k % 3 else None
        state = PidState(xi=u(-6, 6, 2))
        cases.append((k % 3, state, x, sp, u(0.0, 0.03), k % 5 != 0, rate))
    return cases


def _canonical(a: np.ndarray) -> bytes:
    a = np.asarray(a, dtype=float)
    return np.where(np.isnan(a), np.nan, a).tobytes()  # one NaN pattern


def _law_outputs(n: int = GOLDEN_CASES) -> np.ndarray:
    """(n, 5, 2, 3): force, integral, position and velocity errors, the new xi of each case
    (the (2,) rows padded with NaN)."""
    laws, rows = _laws(), []
    for i, state, x, sp, dt, integrate, rate in _law_cases(n):
        new, out = laws[i].step(state, x, sp, dt, integrate, rate=rate)
        pad = np.full((2, 2, 3), np.nan)
        pad[0, :, 0], pad[1, :, 0] = out.integral, new.xi
        rows.append(np.concatenate([[out.force, out.position_error, out.velocity_error], pad]))
    return np.array(rows)


MAPPED = ArduCopterParams(  # RCMAP moved, reversed roll and throttle, uneven ranges
    roll=RcChannelMap(3, min=1050, trim=1480, max=1950, dead_zone=15, reversed=True),
    pitch=RcChannelMap(4, min=1000, trim=1500, max=2000, dead_zone=0),
    throttle=RcChannelMap(1, min=1000, trim=1500, max=1900, dead_zone=25, reversed=True),
    yaw=RcChannelMap(7, trim=1490),
    angle_max=math.radians(45.0),
    hover_throttle=0.45,
    thrust_max=35.0,
    pilot_yaw_rate=math.radians(90.0),
)
VEHICLES = (
    default_arducopter_params(32.0, 0.5),
    default_arducopter_params(20.0, 0.35, angle_boost=False),
    MAPPED,
    default_arducopter_params(15.0, 0.6, angle_max=math.radians(70.0)),
)


def _actuation_cases(n: int, seed: int = 23) -> list[tuple]:
    """(force (2, 3), headings (2,), thrust factors or None): hover-sized forces, tilts out
    past ANGLE_MAX, a thrust beyond the motors, a force pointing down."""
    rng = np.random.default_rng(seed)
    u = rng.uniform
    cases = []
    for k in range(n):
        up = u(-2.0, 40.0, 2)
        side = u(-1, 1, (2, 2)) * up[:, None] * (2.5 if k % 4 == 0 else 0.6)
        force = np.column_stack((side, up))
        k_est = None if k % 2 else u(0.6, 1.2, 2).tolist()
        cases.append((force, u(-4, 4, 2), k_est))
    return cases


def _actuation_outputs(n: int = GOLDEN_CASES) -> np.ndarray:
    """(n, 2, 18) PWM of each case's two commands."""
    acts = [Actuation([v, w]) for v, w in zip(VEHICLES, VEHICLES[1:] + VEHICLES[:1], strict=True)]
    rows = []
    for k, (force, headings, k_est) in enumerate(_actuation_cases(n)):
        rows.append([c.channels for c in acts[k % len(acts)].command(0.0, force, headings, k_est)])
    return np.array(rows, dtype=np.int64)


def _golden() -> dict[str, np.ndarray]:
    with np.load(GOLDEN) as data:
        return {k: data[k] for k in data.files}


# -- the law --------------------------------------------------------------------------------


def test_pid_kernel_equals_its_uncompiled_self() -> None:
    laws = _laws()
    kernel = law_mod.compiled_pid_kernel()
    plain = uncompiled(kernel)
    assert isinstance(kernel, FrozenKernel)  # numba is installed: this compares two runs
    for i, state, x, sp, dt, integrate, rate in _law_cases(1500, seed=5):
        law = laws[i]
        v, n_dot = (law_mod._NO_RATE, law_mod._NO_RATE) if rate is None else (rate.v, rate.n_dot)
        args = (
            law._consts, state.xi, x.p_uav, x.v_uav, sp.p, sp.n, v, n_dot, x.n, x.omega, dt,
            rate is not None, integrate and x.valid,
        )  # fmt: skip
        got, want = np.empty((4, 2, 3)), np.empty((4, 2, 3))
        kernel(got, *args)
        plain(want, *args)
        np.testing.assert_allclose(got, want, SELF_RTOL, SELF_ATOL, equal_nan=True)


def test_pid_step_gives_the_recorded_numbers() -> None:
    want, got = _golden()["law"], _law_outputs()
    assert got.shape == want.shape
    assert (np.isnan(got) == np.isnan(want)).all()  # the same outputs undefined
    np.testing.assert_allclose(got, want, rtol=LAW_RTOL, atol=LAW_ATOL, equal_nan=True)


def test_pid_step_keeps_its_contract() -> None:
    """Outputs are fresh arrays of the documented shapes; a still set-point, a frozen or an
    invalid x leave xi; dt < 0 is refused; `PidController`'s route gives the same."""
    law = _laws()[1]
    _, state, x, sp, dt, _, rate = _law_cases(2)[1]  # a moving set-point
    new, out = law.step(state, x, sp, dt, True)
    assert out.force.shape == out.position_error.shape == out.velocity_error.shape == (2, 3)
    assert out.integral.shape == new.xi.shape == (2,) and out.t == x.t
    assert np.array_equal(out.integral, state.xi)  # the xi used, as given
    assert not np.shares_memory(out.force, law.step(state, x, sp, dt)[1].force)
    held, _ = law.step(state, x, sp, dt, integrate=False)
    assert np.array_equal(held.xi, state.xi)
    a = law.step(state, x, sp, dt, True, rate=SetpointRate(0.0, sp.p * 0.0, sp.p * 0.0))[1]
    b = law.step(state, x, sp, dt, True)[1]  # a zero rate moves nothing
    assert np.array_equal(a.force, b.force)
    with pytest.raises(ValueError, match="dt must be >= 0"):
        law.step(state, x, sp, -1.0)
    moving = Setpoint(sp.t, sp.p, sp.n, rate.v, rate.n_dot)
    for s, r in ((sp, None), (moving, rate)):  # the loop's route: the set-point's own rate
        got = PidController(law, None).step(state, x, s, dt, True)
        want = law.step(state, x, s, dt, True, rate=r)
        assert _canonical(got[0].xi) == _canonical(want[0].xi)
        assert _canonical(got[1].force) == _canonical(want[1].force)


# -- the actuation -----------------------------------------------------------------------


def test_actuation_kernel_equals_its_uncompiled_self() -> None:
    kernel = act_mod.compiled_actuation_kernel()
    plain = uncompiled(kernel)
    acts = [Actuation([VEHICLES[k], VEHICLES[(k + 1) % 4]]) for k in range(4)]
    for k, (force, headings, k_est) in enumerate(_actuation_cases(1500, seed=3)):
        act = acts[k % 4]
        ks = act._ones if k_est is None else np.array(k_est)
        args = (act._consts, act._tables, force, headings, ks)
        got, want = np.zeros((2, 18), dtype=np.int64), np.zeros((2, 18), dtype=np.int64)
        assert kernel(got, *args) == plain(want, *args)
        assert got.tolist() == want.tolist()


def test_actuation_gives_the_recorded_pwm() -> None:
    want, got = _golden()["actuation"], _actuation_outputs()
    assert got.shape == want.shape and got.dtype == want.dtype
    assert (got == want).all(), np.argwhere(got != want)[:10]


@pytest.mark.parametrize("params", VEHICLES)
def test_tilt_limits(params: ArduCopterParams) -> None:
    """At, near and past ANGLE_MAX: past it every force of one azimuth and vertical part gives
    the sticks of the limit (the tilt is clamped, the azimuth kept); at it, where only
    hypot's last bit decides, the compiled and the uncompiled command differ by at most 1 us
    on a channel."""
    act = Actuation([params, params])
    plain = uncompiled(act_mod.compiled_actuation_kernel())
    limit = math.tan(params.angle_max)
    rng = np.random.default_rng(8)
    for _ in range(100):
        az, up = rng.uniform(-math.pi, math.pi), rng.uniform(5.0, 30.0)
        headings = rng.uniform(-math.pi, math.pi, 2)
        rows = []
        for tilt in limit * (1.0 + np.array([-1e-15, 0.0, 1e-15, 1e-9, 1e-3, 0.3])):
            horiz = up * tilt * np.array([math.cos(az), math.sin(az)])
            force = np.array([[*horiz, up], [*(0.1 * horiz), up]])
            cmds = act.command(0.0, force, headings)
            want = np.empty((2, 18), dtype=np.int64)
            plain(want, act._consts, act._tables, force, headings, act._ones)
            got = np.array([c.channels for c in cmds])
            assert np.abs(got - want).max() <= 1
            rows.append(got[0])
        assert (rows[4] == rows[5]).all() and np.abs(rows[3] - rows[5]).max() <= 1


def test_actuation_refuses_what_it_cannot_command() -> None:
    act = Actuation([VEHICLES[0], VEHICLES[2]])
    good = np.array([[0.0, 0.0, 15.0], [0.5, -0.5, 15.0]])
    bad = good.copy()
    bad[1, 2] = math.nan
    with pytest.raises(ValueError, match=r"force must be finite, got \[0\.5, -0\.5, nan\]"):
        act.command(0.0, bad, np.zeros(2))
    with pytest.raises(ValueError, match=r"thrust_factor_estimate must be positive, got 0\.0"):
        act.command(0.0, good, np.zeros(2), [1.0, 0.0])
    with pytest.raises(ValueError, match="heading must be finite, got inf"):
        act.command(0.0, good, np.array([0.0, math.inf]))
    with pytest.raises(ValueError, match="force must be finite"):
        force_to_channels(bad[1], 0.0, VEHICLES[0])
    with pytest.raises(IndexError):
        act.command(0.0, good, np.zeros(2), [1.0])
    cmds = act.command(0.5, good.tolist(), [0.1, 0.2], (1.0, 0.9))  # sequences: as arrays
    assert [c.channels for c in cmds] == [
        force_to_channels(good[0], 0.1, VEHICLES[0]),
        force_to_channels(good[1], 0.2, VEHICLES[2], 0.9),
    ]
    assert [(c.t, c.vehicle) for c in cmds] == [(0.5, "uav1"), (0.5, "uav2")]


def test_expo_bisection_equals_its_uncompiled_self() -> None:
    """The rarely taken bisection of the hover expo (math.pow(mid, 3.0): libm's pow, compiled
    and uncompiled alike)."""
    from sitl.kernels import compiled

    bisect = compiled(act_mod._bisect_expo)
    plain = uncompiled(bisect)
    rng = np.random.default_rng(4)
    for p, e in zip(rng.uniform(0, 1, 300), rng.uniform(-0.5, 1.0, 300), strict=True):
        assert bisect(p, e) == pytest.approx(plain(float(p), float(e)), rel=1e-15)


if __name__ == "__main__":  # write the golden outputs again (after a law change that is meant)
    np.savez_compressed(GOLDEN, law=_law_outputs(), actuation=_actuation_outputs())
    print(f"wrote {GOLDEN}")


def _variants(a: np.ndarray) -> list[np.ndarray]:
    """a as read-only, as a non-contiguous view and as itself."""
    ro = a.copy()
    ro.flags.writeable = False
    strided = np.repeat(a[..., None], 2, axis=-1)[..., 0]
    return [a, ro, strided]


def test_no_tick_compiles_and_any_array_kind_gives_the_same_numbers() -> None:
    """The per-tick kernels never compile after warm-up (`freeze`: in flight a compile is a
    stall of seconds that fires the failsafes): read-only set-points (a finished transition
    shares them) use the read-only version, other kinds of arrays are converted to float64
    arrays first (`FrozenKernel`) with the same bits."""
    kernels = [
        law_mod.compiled_pid_kernel().dispatcher,
        act_mod.compiled_actuation_kernel().dispatcher,
    ]
    for kernel in (*kernels, compiled_estimate().dispatcher):
        assert not kernel._can_compile, kernel
    counts = [len(k.signatures) for k in kernels]
    law = _laws()[1]
    act = Actuation([default_arducopter_params(32.0, 0.5)] * 2)
    for _, state, x, sp, dt, integrate, rate in _law_cases(60):
        ref_state, ref = law.step(state, x, sp, dt, integrate, rate)
        for p in _variants(sp.p):
            for n in _variants(sp.n):
                new_state, out = law.step(state, x, Setpoint(sp.t, p, n), dt, integrate, rate)
                assert _canonical(out.force) == _canonical(ref.force)
                assert _canonical(new_state.xi) == _canonical(ref_state.xi)
        if not np.isfinite(ref.force).all():
            continue
        ref_cmd = act.command(0.0, ref.force, x.yaw_uav)
        for f in _variants(ref.force):
            for h in _variants(np.asarray(x.yaw_uav)):
                assert act.command(0.0, f, h) == ref_cmd
    assert [len(k.signatures) for k in kernels] == counts


def test_one_warm_up_builds_and_freezes_every_flight_kernel() -> None:
    """`warm_flight_kernels` (what the flight calls before any link opens) leaves every kernel
    the flight runs built and frozen: no tick compiles."""
    from groundstation.control.warm import FLIGHT_KERNELS, warm_flight_kernels

    warm_flight_kernels()
    for build in FLIGHT_KERNELS:
        kernel = build()
        assert isinstance(kernel, FrozenKernel), build
        assert not kernel.dispatcher._can_compile, build
    assert len(FLIGHT_KERNELS) == len(set(FLIGHT_KERNELS)) == 7
