"""`decode_frame` (checks on floats) against the decode it replaced: the same frames
bit for bit and the same drop reason and message, on random and hostile datagrams."""

from __future__ import annotations

import math

import numpy as np

from mocap.udp import (
    BODY,
    HEADER,
    MAGIC,
    MAX_BODIES,
    MAX_DATAGRAM,
    MAX_TIME,
    QUAT_NORM_TOL,
    VERSION,
    DatagramError,
    DecodedBody,
    DecodedFrame,
    decode_frame,
)


def reference_decode_frame(data: bytes) -> DecodedFrame:
    """The earlier numpy decode, kept as the reference."""
    n = len(data)
    if n > MAX_DATAGRAM:
        raise DatagramError("oversized", f"{n} bytes")
    if n < HEADER.size:
        raise DatagramError("truncated", f"{n} bytes, header is {HEADER.size}")
    magic, version, _flags, count, frame_number, capture_time = HEADER.unpack_from(data, 0)
    if magic != MAGIC:
        raise DatagramError("malformed", "bad magic")
    if version != VERSION:
        raise DatagramError("malformed", f"version {version}")
    if count > MAX_BODIES:
        raise DatagramError("malformed", f"{count} bodies")
    expected = HEADER.size + count * BODY.size
    if n < expected:
        raise DatagramError("truncated", f"{n} bytes, {count} bodies need {expected}")
    if n > expected:
        raise DatagramError("malformed", f"{n - expected} trailing bytes")
    if not math.isfinite(capture_time):
        raise DatagramError("nan", "capture time")
    if abs(capture_time) > MAX_TIME:
        raise DatagramError("time_jump", f"capture time {capture_time:g} s")
    bodies = []
    names = set()
    for i in range(count):
        raw, valid, t, *vals = BODY.unpack_from(data, HEADER.size + i * BODY.size)
        stripped = raw.rstrip(b"\0")
        if not stripped or b"\0" in stripped or valid > 1:
            raise DatagramError("malformed", f"body {i} name or flag")
        try:
            name = stripped.decode("utf-8")
        except UnicodeDecodeError as e:
            raise DatagramError("malformed", f"body {i} name") from e
        if name in names:
            raise DatagramError("malformed", f"body {name!r} twice")
        names.add(name)
        p = np.array(vals[:3])
        q = np.array(vals[3:])
        if valid:
            if not (math.isfinite(t) and np.all(np.isfinite(p)) and np.all(np.isfinite(q))):
                raise DatagramError("nan", f"body {name!r}")
            norm = math.hypot(*q)
            if abs(norm - 1.0) > QUAT_NORM_TOL:
                raise DatagramError("malformed", f"body {name!r} quaternion norm {norm}")
            q = q / norm
        else:
            p = np.full(3, np.nan)
            q = np.full(4, np.nan)
        bodies.append(DecodedBody(name, bool(valid), t, p, q))
    return DecodedFrame(frame_number, capture_time, tuple(bodies))


def _outcome(decode, data: bytes):
    try:
        return decode(data)
    except DatagramError as e:
        return (e.reason, str(e))


def _same(a, b) -> None:
    if isinstance(a, tuple) or isinstance(b, tuple):
        assert a == b
        return
    assert (a.frame_number, a.capture_time) == (b.frame_number, b.capture_time)
    for x, y in zip(a.bodies, b.bodies, strict=True):
        assert (x.name, x.valid) == (y.name, y.valid)
        assert np.float64(x.capture_time).tobytes() == np.float64(y.capture_time).tobytes()
        for u, v in ((x.position, y.position), (x.orientation, y.orientation)):
            assert u.dtype == v.dtype == np.float64 and u.shape == v.shape
            assert u.tobytes() == v.tobytes()


def test_random_and_hostile_datagrams_decode_as_before() -> None:
    rng = np.random.default_rng(14)
    specials = [math.nan, math.inf, -math.inf, 1e308, -1e308, 0.0, -0.0, 5e-324]
    reasons = set()
    for k in range(4000):
        count = int(rng.integers(1, 5))
        parts = [HEADER.pack(MAGIC, VERSION, 0, count, k, 0.01 * k)]
        for i in range(count):
            q = rng.normal(size=4)
            q *= (1.0 + rng.uniform(-2e-3, 2e-3)) / np.linalg.norm(q)
            vals = [0.01 * k + 1e-4 * i, *rng.uniform(-5.0, 5.0, 3), *q]
            if rng.random() < 0.3:  # a special value in t, position or quaternion
                vals[int(rng.integers(0, 8))] = specials[int(rng.integers(0, len(specials)))]
            if rng.random() < 0.05:  # finite terms whose sum overflows
                vals[1:3] = [1e308, 1e308]
            valid = int(rng.random() < 0.85)
            parts.append(BODY.pack(f"b{i}".encode(), valid, *vals))
        data = b"".join(parts)
        new, old = _outcome(decode_frame, data), _outcome(reference_decode_frame, data)
        _same(new, old)
        reasons.add(new[0] if isinstance(new, tuple) else "ok")
    assert reasons == {"ok", "nan", "malformed"}
