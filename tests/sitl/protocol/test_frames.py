"""`MessageFrames` (sitl/protocol/frames.py) against pymavlink's own encoder, parser and the
simulated vehicle.

Two links start in the same state: on one, pymavlink encodes and sends every message; on the
other, RC_CHANNELS_OVERRIDE goes through `MessageFrames` and every other message through
pymavlink. The bytes written, the sequence numbers, the signing timestamps and the sent
counters must be the same after every message.
"""

from __future__ import annotations

import random
import time

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as m2

from sitl.protocol.frames import MessageFrames
from sitl.protocol.signing import SignedMAVLink
from sitl.wire.mavlink_vehicle import SimArduCopter

KEY = bytes(range(40, 72))
RC = m2.MAVLink_rc_channels_override_message
U16 = 65535


class _Buffer:
    def __init__(self) -> None:
        self.frames: list[bytes] = []

    def write(self, buf: bytes) -> None:
        self.frames.append(bytes(buf))


def _link(signed: bool, timestamp: int, link_id: int = 7) -> m2.MAVLink:
    mav = m2.MAVLink(_Buffer(), srcSystem=255, srcComponent=m2.MAV_COMP_ID_MISSIONPLANNER)
    if signed:  # as mavutil.mavfile.setup_signing sets it up
        mav.signing.secret_key = KEY
        mav.signing.sign_outgoing = True
        mav.signing.link_id = link_id
        mav.signing.timestamp = timestamp
    return mav


def _channel_sets(rng: random.Random) -> list[tuple[int, ...]]:
    """Overrides of every kind: the flight's 18 channels, released channels (0 on 1-8, 65534
    on 9-18), leave-alone (65535), trailing zeros of every length (the payload is cut at its
    last non-zero byte), values whose high or low byte is zero, all zero, all 65535."""
    fixed = [
        (1500, 1500, 1400, 1500) + (U16,) * 4 + (0,) * 10,
        (0,) * 8 + (65534,) * 10,  # release_rc
        (0,) * 18,
        (U16,) * 18,
        (U16,) * 8 + (0,) * 10,
        (1500,) * 8 + (256,) + (0,) * 9,  # chan9's low byte is zero
        (1,) + (0,) * 17,
        (0,) * 17 + (1,),
        (0,) * 17 + (256,),
        (1000, 2000, 1000, 2000, 0, 0, 0, 0, 1500, 0, U16, 2000, 0, 0, 0, 0, 0, 0),
    ]
    fixed += [(1500,) * n + (0,) * (18 - n) for n in range(19)]
    specials = (0, 1, 255, 256, 1000, 1500, 2000, 65280, 65534, U16)
    randoms = []
    for _ in range(300):
        n = rng.randrange(19)
        ch = [
            rng.choice(specials) if rng.random() < 0.5 else rng.randrange(U16 + 1) for _ in range(n)
        ]
        randoms.append(tuple(ch) + (0,) * (18 - n))
    return fixed + randoms


def _other(mav: m2.MAVLink, k: int) -> None:
    """A message pymavlink sends on the link between overrides."""
    if k % 3 == 0:
        mav.heartbeat_send(m2.MAV_TYPE_GCS, m2.MAV_AUTOPILOT_INVALID, 0, 0, m2.MAV_STATE_ACTIVE)
    elif k % 3 == 1:
        mav.command_long_send(1, 1, m2.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
    else:
        mav.param_request_read_send(1, 1, b"RC_OVERRIDE_TIME", -1)


def _state(mav: m2.MAVLink) -> tuple[int, ...]:
    s = mav.signing
    return mav.seq, s.timestamp, s.link_id, mav.total_packets_sent, mav.total_bytes_sent


@pytest.mark.parametrize(
    ("signed", "timestamp"),
    [(False, 0), (True, 1 << 40), (True, (1 << 48) - 300), (True, 0)],
    ids=["plain", "signed", "signed-48-bit-wrap", "signed-from-0"],
)
def test_frames_are_pymavlinks_bytes_for_every_sequence_number(
    signed: bool, timestamp: int
) -> None:
    rng = random.Random(14)
    ref, ours = _link(signed, timestamp), _link(signed, timestamp)
    frames = MessageFrames(ours, RC)
    sets = _channel_sets(rng)
    seqs = set()
    for k in range(3 * 256 + 40):  # every sequence number, wrapping three times
        ch = sets[k % len(sets)]
        target = (rng.randrange(256), rng.randrange(256)) if k % 50 == 7 else (1, 1)
        if k % 97 == 11:  # an all-zero payload: pymavlink keeps one byte of it
            target, ch = (0, 0), (0,) * 18
        if k % 5 == 0:
            _other(ref, k)
            _other(ours, k)
        seqs.add(ours.seq)
        ref.send(ref.rc_channels_override_encode(*target, *ch))
        frames.set(*target, *ch)
        frames.send()
        assert ours.file.frames == ref.file.frames, (k, ch)
        assert _state(ours) == _state(ref)
    assert seqs == set(range(256))
    if signed:  # strictly increasing timestamps over every frame, ours and pymavlink's
        stamps = [int.from_bytes(f[-12:-6], "little") for f in ours.file.frames]
        expected = [(timestamp + i) & ((1 << 48) - 1) for i in range(len(stamps))]
        assert stamps == expected
    assert all((f[2] & m2.MAVLINK_IFLAG_SIGNED != 0) is signed for f in ours.file.frames)


def test_pack_is_message_pack_and_signing_can_be_turned_on_and_off() -> None:
    ref, ours = _link(False, 0), _link(False, 0)
    frames = MessageFrames(ours, RC)
    ch = (1100, 1200, 1300, 1400) + (U16,) * 4 + (0,) * 10
    frames.set(3, 1, *ch)
    msg = ref.rc_channels_override_encode(3, 1, *ch)
    for sign in (False, True, False, True):
        for mav in (ref, ours):
            mav.signing.secret_key = KEY
            mav.signing.sign_outgoing = sign
            mav.signing.link_id = 2
        for seq in (0, 1, 254, 255):
            ref.seq = ours.seq = seq
            assert frames.pack() == msg.pack(ref)  # pack: the timestamp moves, not the seq
            assert _state(ours) == _state(ref)


@pytest.mark.parametrize("receiver", [m2.MAVLink, SignedMAVLink])
@pytest.mark.parametrize("signed", [False, True])
def test_pymavlinks_parser_accepts_the_frames(signed: bool, receiver: type) -> None:
    sender = _link(signed, 10**9)
    frames = MessageFrames(sender, RC)
    rx = receiver(_Buffer(), srcSystem=1, srcComponent=1)
    if signed:
        rx.signing.secret_key = KEY
        rx.signing.timestamp = 10**9 - 1000
    sets = _channel_sets(random.Random(3))[:300]
    for ch in sets:
        frames.set(1, 1, *ch)
        frames.send()
    got = rx.parse_buffer(b"".join(sender.file.frames))
    assert [m.get_type() for m in got] == ["RC_CHANNELS_OVERRIDE"] * len(sets)
    for m, ch in zip(got, sets, strict=True):
        assert [getattr(m, f"chan{i}_raw") for i in range(1, 19)] == list(ch)
        assert (m.get_srcSystem(), m.get_srcComponent()) == (255, m2.MAV_COMP_ID_MISSIONPLANNER)
        assert m.get_signed() is signed
    assert [m.get_seq() for m in got] == [k % 256 for k in range(len(sets))]
    if signed:
        assert rx.signing.goodsig_count == len(sets)
        assert rx.signing.badsig_count == 0


@pytest.mark.parametrize("signed", [False, True])
def test_the_simulated_vehicle_takes_the_overrides(signed: bool) -> None:
    vehicle = SimArduCopter(1, ("127.0.0.1", 0), signing_key=KEY if signed else None)
    conn = mavutil.mavlink_connection(
        f"udpout:127.0.0.1:{vehicle.address[1]}", source_system=255, source_component=190
    )
    conn.mav = SignedMAVLink(conn, srcSystem=255, srcComponent=190)
    if signed:
        conn.setup_signing(KEY, sign_outgoing=True, link_id=1)
    frames = MessageFrames(conn.mav, RC)
    try:
        for sent, throttle in enumerate(range(1100, 1400, 10), start=1):
            ch = (1500, 1450, throttle, 1520) + (U16,) * 4 + (0,) * 10
            conn.mav.heartbeat_send(m2.MAV_TYPE_GCS, m2.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            frames.set(1, 1, *ch)
            frames.send()
            deadline = time.monotonic() + 2.0
            while vehicle.counters().rc_overrides < sent and time.monotonic() < deadline:
                vehicle.service()
            assert vehicle.counters().rc_overrides == sent
            assert vehicle.status().channels[:4] == ch[:4]
        counters = vehicle.counters()
        assert (counters.bad_data, counters.unsigned_rejected) == (0, 0)
        assert counters.bad_signature_rejected == 0
    finally:
        conn.close()
        vehicle.close()


def test_messages_with_arrays_or_text_are_refused() -> None:
    mav = _link(False, 0)
    with pytest.raises(ValueError, match="STATUSTEXT: only messages of scalar numeric fields"):
        MessageFrames(mav, m2.MAVLink_statustext_message)
    with pytest.raises(ValueError, match="PARAM_SET"):
        MessageFrames(mav, m2.MAVLink_param_set_message)
