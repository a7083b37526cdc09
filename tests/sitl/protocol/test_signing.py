"""Verify-first signing (sitl/protocol/signing.py) against pymavlink's own signing.

The senders are stock pymavlink `MAVLink` objects with `signing` set up as
``mavutil.setup_signing`` does; the receivers are the stock class and `SignedMAVLink`.
"""

from __future__ import annotations

import time

import pytest
from pymavlink.dialects.v20 import ardupilotmega as m2

from sitl.protocol.signing import SignedMAVLink
from sitl.wire.mavlink_vehicle import SimArduCopter, signing_timestamp_now
from tests.sitl.wire.test_sitl_mavlink import Gcs, ManualClock

KEY = bytes(range(32))
FORGED_KEY = bytes(range(100, 132))


class _Buffer:
    def __init__(self) -> None:
        self.data = bytearray()

    def write(self, buf: bytes) -> None:
        self.data += buf

    def take(self) -> bytes:
        out, self.data = bytes(self.data), bytearray()
        return out


def _sender(key: bytes, sysid: int = 1, link_id: int = 0, timestamp: int = 0) -> m2.MAVLink:
    buf = _Buffer()
    mav = m2.MAVLink(buf, srcSystem=sysid, srcComponent=1)
    mav.signing.secret_key = key
    mav.signing.sign_outgoing = True
    mav.signing.link_id = link_id
    mav.signing.timestamp = timestamp or signing_timestamp_now()
    return mav


def _receiver(cls: type) -> m2.MAVLink:
    mav = cls(_Buffer(), srcSystem=255, srcComponent=190)
    mav.robust_parsing = True
    mav.signing.secret_key = KEY
    mav.signing.timestamp = signing_timestamp_now()
    return mav


def _heartbeat(mav: m2.MAVLink) -> bytes:
    mav.heartbeat_send(m2.MAV_TYPE_QUADROTOR, m2.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 0, 0)
    return mav.file.take()


def _accepted(rx: m2.MAVLink, data: bytes) -> int:
    return sum(m.get_type() == "HEARTBEAT" for m in rx.parse_buffer(data) or ())


@pytest.mark.parametrize("cls, survives", [(m2.MAVLink, False), (SignedMAVLink, True)])
def test_one_forged_frame_does_not_lock_out_the_genuine_stream(cls: type, survives: bool) -> None:
    """Issue 12 item 5: a frame on the vehicle's stream key (link id 0, its sysid) signed with
    a random key and a timestamp ahead of the genuine one. pymavlink's stock check stores the
    forged timestamp before the signature fails, so every genuine frame after it is "old";
    the verify-first check keeps the stream."""
    genuine = _sender(KEY)
    forger = _sender(FORGED_KEY, timestamp=genuine.signing.timestamp + 100_000)  # +1 s
    rx = _receiver(cls)
    assert _accepted(rx, _heartbeat(genuine)) == 1
    assert _accepted(rx, _heartbeat(forger)) == 0
    later = sum(_accepted(rx, _heartbeat(genuine)) for _ in range(50))
    assert later == (50 if survives else 0)


def test_verify_first_keeps_pymavlinks_other_rules() -> None:
    """What pymavlink accepts and rejects otherwise is unchanged: honest traffic passes,
    replays and wrong keys fail, a new stream far in the past fails, unsigned fails."""
    stock, ours = _receiver(m2.MAVLink), _receiver(SignedMAVLink)
    genuine = _sender(KEY, link_id=3)
    for _ in range(200):
        frame = _heartbeat(genuine)
        assert _accepted(stock, frame) == _accepted(ours, frame) == 1
        assert _accepted(stock, frame) == _accepted(ours, frame) == 0  # a replay
    stale = _sender(KEY, link_id=4, timestamp=ours.signing.timestamp - 10_000_000)
    frame = _heartbeat(stale)
    assert _accepted(stock, frame) == _accepted(ours, frame) == 0
    wrong = _heartbeat(_sender(FORGED_KEY, link_id=5))
    assert _accepted(stock, wrong) == _accepted(ours, wrong) == 0
    plain = m2.MAVLink(_Buffer(), srcSystem=1, srcComponent=1)
    frame = _heartbeat(plain)
    assert _accepted(stock, frame) == _accepted(ours, frame) == 0
    assert ours.signing.badsig_count == stock.signing.badsig_count


def test_the_simulated_vehicle_keeps_its_gcs_stream_after_a_forged_frame() -> None:
    """Over UDP: a wrongly signed RC override on the GCS's stream key (sysid 255, its link
    id) with a timestamp 10 s ahead; the genuine overrides after it still apply."""
    clock = ManualClock()
    sim = SimArduCopter(1, ("127.0.0.1", 0), clock=clock, signing_key=KEY)
    gcs = Gcs(sim.address[1], key=KEY, link_id=1)
    forger = Gcs(sim.address[1], key=FORGED_KEY, link_id=1)
    try:
        forger.mav.signing.timestamp = gcs.mav.signing.timestamp + 1_000_000
        gcs.rc(1450, 1550, 1000, 1500, 0, 0, 0, 0)
        _service_until(sim, lambda: sim.counters().rc_overrides == 1)
        forger.rc(1900, 1900, 1900, 1900, 0, 0, 0, 0)
        _service_until(sim, lambda: sim.counters().bad_signature_rejected == 1)
        for k in range(5):
            gcs.rc(1460 + k, 1550, 1000, 1500, 0, 0, 0, 0)
        _service_until(sim, lambda: sim.counters().rc_overrides == 6)
        assert sim.status().channels[:4] == (1464, 1550, 1000, 1500)
    finally:
        gcs.close()
        forger.close()
        sim.close()


def _service_until(sim: SimArduCopter, done, timeout: float = 2.0) -> None:
    deadline = time.monotonic() + timeout
    while not done() and time.monotonic() < deadline:
        sim.service()
        time.sleep(0.005)
    assert done()
