"""Mission targets -> minimum-jerk set-points (Remark 1's p*, n*)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from groundstation.control.setpoints import (
    PEAK_RATE_FACTOR,
    PlannedSetpoints,
    Target,
    TransitionLimits,
    minimum_jerk,
    plan,
    setpoint_at,
    setpoint_rate_at,
)

LIM = TransitionLimits(max_speed=0.25, max_yaw_rate=0.3, min_duration=2.0)
# Section X: hover at 0.4 m along y, turn to x at 60 s, move 1 m in y (to z = 0.5) at 70 s
PAPER = (
    Target(0.0, (0.0, 0.0, 0.4), (0.0, 1.0, 0.0)),
    Target(60.0, None, (1.0, 0.0, 0.0)),
    Target(70.0, (0.0, 1.0, 0.5), None),
)


def yaw(n: np.ndarray) -> float:
    return math.atan2(n[1], n[0])


def test_minimum_jerk_profile():
    assert minimum_jerk(0.0) == (0.0, 0.0) and minimum_jerk(1.0) == (1.0, 0.0)
    assert minimum_jerk(0.5) == (0.5, PEAK_RATE_FACTOR)
    h = 1e-6
    for tau in (0.1, 0.37, 0.8):
        fd = (minimum_jerk(tau + h)[0] - minimum_jerk(tau - h)[0]) / (2 * h)
        assert minimum_jerk(tau)[1] == pytest.approx(fd, rel=1e-8)
    # zero acceleration at both ends: ds/dtau ~ 30 tau^2 near 0
    assert minimum_jerk(1e-4)[1] == pytest.approx(30e-8, rel=1e-3)


def test_paper_mission_durations_and_end_values():
    trs = plan(PAPER, LIM)
    # the 90 deg turn: yaw-limited, T = 15/8 (pi/2) / 0.3 = 9.8175 s
    assert trs[1].t0 == 60.0
    assert trs[1].duration == pytest.approx(PEAK_RATE_FACTOR * (math.pi / 2) / 0.3)
    assert trs[1].duration == pytest.approx(9.817477, abs=1e-6)
    assert trs[2].t0 == 70.0  # the turn has ended by then
    dist = math.hypot(1.0, 0.1)
    assert trs[2].duration == pytest.approx(PEAK_RATE_FACTOR * dist / 0.25)  # 7.5374 s
    # first target from t = 0 without blending
    sp0 = setpoint_at(0.0, PAPER, LIM)
    np.testing.assert_array_equal(sp0.p, [0.0, 0.0, 0.4])
    np.testing.assert_allclose(sp0.n, [0.0, 1.0, 0.0], atol=0)
    t_end = trs[2].t0 + trs[2].duration
    sp = setpoint_at(t_end, PAPER, LIM)
    np.testing.assert_array_equal(sp.p, [0.0, 1.0, 0.5])  # exact at the end
    np.testing.assert_array_equal(sp.n, [1.0, 0.0, 0.0])
    assert setpoint_at(t_end - 1e-3, PAPER, LIM).p[1] < 1.0
    # just before the turn's start nothing has moved; just after it has
    np.testing.assert_array_equal(setpoint_at(59.999, PAPER, LIM).n, [0.0, 1.0, 0.0])
    assert yaw(setpoint_at(60.5, PAPER, LIM).n) < math.pi / 2


def test_continuity_limits_and_rate_consistency():
    ts = np.arange(55.0, 85.0, 0.002)
    sps = [setpoint_at(t, PAPER, LIM) for t in ts]
    rates = [setpoint_rate_at(t, PAPER, LIM) for t in ts]
    p = np.array([s.p for s in sps])
    n = np.array([s.n for s in sps])
    v = np.array([r.v for r in rates])
    nd = np.array([r.n_dot for r in rates])
    # n* horizontal and unit everywhere
    np.testing.assert_allclose(n[:, 2], 0.0, atol=0)
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-15)
    # rates are the derivatives (central differences) -> p and n are C^1
    dt = ts[1] - ts[0]
    np.testing.assert_allclose((p[2:] - p[:-2]) / (2 * dt), v[1:-1], atol=1e-5)
    np.testing.assert_allclose((n[2:] - n[:-2]) / (2 * dt), nd[1:-1], atol=1e-5)
    # velocity itself continuous (no jumps larger than the max acceleration allows)
    assert np.max(np.linalg.norm(np.diff(v, axis=0), axis=1)) < 1e-3
    # limits respected, and reached (the limiting quantity peaks at its bound)
    speed = np.linalg.norm(v, axis=1)
    yaw_rate = np.linalg.norm(nd, axis=1)
    assert speed.max() <= 0.25 + 1e-12 and speed.max() == pytest.approx(0.25, rel=1e-4)
    assert yaw_rate.max() <= 0.3 + 1e-12 and yaw_rate.max() == pytest.approx(0.3, rel=1e-4)
    # zero velocity at the start and end of each transition
    for tr in plan(PAPER, LIM)[1:]:
        for t in (tr.t0, tr.t0 + tr.duration):
            r = setpoint_rate_at(t, PAPER, LIM)
            assert np.linalg.norm(r.v) == 0.0 and np.linalg.norm(r.n_dot) == 0.0


def test_yaw_takes_the_shortest_way():
    a, b = math.radians(170.0), math.radians(-170.0)
    tg = (
        Target(0.0, (0.0, 0.0, 1.0), (math.cos(a), math.sin(a), 0.0)),
        Target(1.0, None, (math.cos(b), math.sin(b), 0.0)),
    )
    tr = plan(tg, LIM)[1]
    assert tr.dyaw == pytest.approx(math.radians(20.0))
    assert tr.duration == pytest.approx(PEAK_RATE_FACTOR * math.radians(20.0) / 0.3)  # 2.18 s
    mid = setpoint_at(tr.t0 + tr.duration / 2, tg, LIM)
    np.testing.assert_allclose(mid.n, [-1.0, 0.0, 0.0], atol=1e-12)  # through 180 deg
    r = setpoint_rate_at(tr.t0 + 0.5, tg, LIM)
    assert np.cross(setpoint_at(tr.t0 + 0.5, tg, LIM).n, r.n_dot)[2] > 0.0  # counter-clockwise


def test_transitions_queue_and_stay_continuous():
    slow = TransitionLimits(max_speed=0.25, max_yaw_rate=0.1, min_duration=2.0)
    trs = plan(PAPER, slow)
    assert trs[1].duration == pytest.approx(PEAK_RATE_FACTOR * (math.pi / 2) / 0.1)  # 29.45 s
    assert trs[2].t0 == pytest.approx(60.0 + trs[1].duration)  # not 70 s: it waits
    np.testing.assert_array_equal(setpoint_at(75.0, PAPER, slow).p, [0.0, 0.0, 0.4])
    t1 = trs[2].t0
    for t in (t1 - 1e-9, t1, t1 + 1e-9):
        assert np.linalg.norm(setpoint_rate_at(t, PAPER, slow).v) < 1e-12
        assert np.linalg.norm(setpoint_rate_at(t, PAPER, slow).n_dot) < 1e-12
    np.testing.assert_allclose(setpoint_at(t1 - 1e-9, PAPER, slow).n, [1, 0, 0], atol=1e-12)


def test_minimum_duration_and_position_only_move():
    tg = (Target(0.0, (0.0, 0.0, 0.4), (1.0, 0.0, 0.0)), Target(5.0, (0.1, 0.0, 0.4), None))
    tr = plan(tg, LIM)[1]
    assert tr.duration == 2.0  # 15/8 * 0.1 / 0.25 = 0.75 s < 2 s
    np.testing.assert_array_equal(setpoint_at(6.0, tg, LIM).n, [1.0, 0.0, 0.0])
    assert setpoint_at(6.0, tg, LIM).p[0] == pytest.approx(0.05)  # s(1/2) = 1/2


def test_rejects_bad_missions():
    with pytest.raises(ValueError):
        plan((), LIM)
    with pytest.raises(ValueError):
        plan((Target(0.0, None, (1.0, 0.0, 0.0)),), LIM)
    with pytest.raises(ValueError):
        plan((Target(0.0, (0, 0, 1), (1.0, 0.0, 0.5)),), LIM)  # not horizontal
    with pytest.raises(ValueError):
        plan((Target(0.0, (0, 0, 1), (1, 0, 0)), Target(5, None, None), Target(4, None, None)), LIM)


def _reference(t: float, trs) -> tuple:
    """The set-point and its rate as the planner's formulas give them, in plain floats."""
    k = max(i for i, tr in enumerate(trs) if i == 0 or tr.t0 <= t)
    tr = trs[k]
    if tr.duration <= 0.0 or t >= tr.t0 + tr.duration:
        s, s_dot = 1.0, 0.0
    else:
        s, ds = minimum_jerk((t - tr.t0) / tr.duration)
        s_dot = ds / tr.duration
    p0, p1, n0 = (tuple(float(a) for a in v) for v in (tr.p0, tr.p1, tr.n0))
    c, sn = math.cos(s * tr.dyaw), math.sin(s * tr.dyaw)
    n = (c * n0[0] - sn * n0[1], sn * n0[0] + c * n0[1], 0.0)
    if s >= 1.0:
        p_out, n_out = p1, tuple(float(a) for a in tr.n1)
    else:
        p_out, n_out = tuple(a + s * (b - a) for a, b in zip(p0, p1, strict=True)), n
    v = tuple(s_dot * (b - a) for a, b in zip(p0, p1, strict=True))
    w = s_dot * tr.dyaw
    return p_out, n_out, v, (w * -n[1], w * n[0], w * 0.0)


def test_planned_setpoints_equal_the_formulas_bit_for_bit_and_share_finished_arrays():
    """Every 4 ms through the paper mission (transition edges included): `setpoint` (one
    evaluation a tick) is `at` and `rate_at` together and the formulas' floats exactly, signs
    of zero included; after a transition's end the same read-only arrays come back."""
    trs = plan(PAPER, LIM)
    planned = PlannedSetpoints(trs)
    edges = [tr.t0 + tr.duration for tr in trs] + [tr.t0 for tr in trs]
    times = [k * 4e-3 for k in range(22_500)] + [
        e + d * 1e-10 for e in edges for d in range(-20, 21)
    ]
    for t in times:
        sp, at, rate = planned.setpoint(t), planned.at(t), planned.rate_at(t)
        want = _reference(t, trs)
        for got, (a, b) in zip(
            want, ((sp.p, at.p), (sp.n, at.n), (sp.v, rate.v), (sp.n_dot, rate.n_dot)), strict=True
        ):
            assert a.tobytes() == b.tobytes() == np.array(got).tobytes(), t
        assert sp.t == at.t == rate.t == t
    late = planned.setpoint(200.0)
    assert late.p is planned.setpoint(300.0).p and not late.p.flags.writeable
    with pytest.raises(ValueError):
        late.v[0] = 1.0
