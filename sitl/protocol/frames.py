"""MAVLink 2 frames of one message type, byte for byte pymavlink's, without its per-send objects.

pymavlink packs every message it sends through ``MAVLink_message.pack`` -> ``_pack`` (pymavlink
``generator/mavgen_python.py``, in every generated dialect): a new ``MAVLink_header``, a
``struct`` pack of the fields, an ``x25crc`` object, ``struct`` packs of the CRC and, on a
signing link, ``sign_packet``; then ``MAVLink.send`` writes the bytes to the connection
(``mavutil.mavfile.write``) and moves the link's sequence number. For the control loop's RC
override, sent to each vehicle every tick, that machinery is most of the link work.
`MessageFrames` makes the same bytes from the same definitions and the same link state:

- the message class's ``id``, ``crc_extra``, ``fieldnames`` (the ``*_encode`` argument order),
  ``ordered_fieldnames`` and ``unpacker`` (the payload's wire order and struct format);
- the header from pymavlink's own ``MAVLink_header.pack`` (magic 0xFD, payload length,
  incompat flags with ``MAVLINK_IFLAG_SIGNED`` when ``mav.signing.sign_outgoing``, compat
  flags 0, sequence, system, component, 24-bit message id), built once per payload length;
- the payload's trailing zero bytes stripped (at least one byte kept: ``_pack``'s
  ``while plen > 1 and payload[plen - 1] == 0``);
- the CRC-16/MCRF4XX over the frame after the magic byte and then ``crc_extra``, computed with
  ``fastcrc.crc16.mcrf4xx``, which pymavlink's ``x25crc`` calls;
- ``sign_packet``: the link id and the low 6 bytes of ``mav.signing.timestamp`` (``struct``
  ``<BQ`` cut to 7 bytes) appended, SHA-256 of the secret key then the whole frame so far, its
  first 6 bytes appended, and the timestamp advanced by one (the same SHA-256, from CPython's
  own module rather than OpenSSL's: half the cost on a cold cache, the loop's case);
- ``MAVLink.send``: written with the connection's ``write`` (the same socket or serial port
  pymavlink uses), then ``mav.seq = (seq + 1) % 256`` and the sent counters.

The sequence number and the signing timestamp are the link's own (``mav.seq``,
``mav.signing``), so these frames interleave with the messages pymavlink sends on the link
(heartbeats, commands, parameters) exactly as pymavlink's own would. ``mav.srcSystem`` and
``mav.srcComponent`` are read once per payload length (a link's ids do not change); the send
callback of ``MAVLink.send`` (``set_send_callback``) is not called.
tests/sitl/protocol/test_frames.py compares the bytes with pymavlink's for every sequence
number, plain and signed.
"""

from __future__ import annotations

import struct
from collections.abc import Callable
from operator import itemgetter
from typing import Any

from fastcrc.crc16 import mcrf4xx
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

try:  # CPython's own SHA-256: hashlib's (OpenSSL's) digest at half its cost on a cold cache
    from _sha256 import sha256 as _sha256  # type: ignore[import-not-found]
except ImportError:  # pragma: no cover - Python 3.12+ names it _sha2; else OpenSSL's
    try:
        from _sha2 import sha256 as _sha256  # type: ignore[import-not-found,no-redef]
    except ImportError:
        from hashlib import sha256 as _sha256  # type: ignore[assignment]

__all__ = ["MessageFrames"]

_SEQ = tuple(bytes((s,)) for s in range(256))
_CRC = struct.Struct("<H")
_LINK_STAMP = struct.Struct("<BQ")  # sign_packet: link id, timestamp (first 7 bytes kept)


class MessageFrames:
    """Frames of one pymavlink message class on one link (`mav`), fields set by `set`.

    `set` takes the values in the order of the message's ``*_encode`` arguments and keeps the
    payload; `pack` makes the next frame as ``MAVLink_message.pack(mav)`` would (the signing
    timestamp advances, the sequence number does not); `send` packs, writes it on the link's
    connection and moves the sequence number, as ``MAVLink.send`` does. `write`: where `send`
    writes the frames (default: the connection's ``mav.file.write``).
    """

    def __init__(
        self,
        mav: mavlink2.MAVLink,
        message: type[mavlink2.MAVLink_message],
        write: Callable[[bytes], object] | None = None,
    ) -> None:
        if any(message.array_lengths) or "char" in message.fieldtypes:
            raise ValueError(f"{message.msgname}: only messages of scalar numeric fields")
        self._mav = mav
        self._signing = mav.signing
        self._write = mav.file.write if write is None else write
        self._msg_id = message.id
        self._crc_extra = bytes((message.crc_extra,))
        self._pack_payload = message.unpacker.pack
        index = [message.fieldnames.index(name) for name in message.ordered_fieldnames]
        self._wire_order: Callable[[tuple[Any, ...]], Any] = (
            itemgetter(*index) if len(index) > 1 else lambda v: (v[index[0]],)
        )
        self._heads: dict[int, tuple[bytes, bytes, int, bytes, int]] = {}
        self._prefix = b""  # (magic, len, incompat, compat) of an unsigned frame
        self._prefix_signed = b""
        self._crc0 = 0  # the CRC state after the unsigned prefix's len, incompat, compat
        self._crc0_signed = 0
        self._rest = b""  # after the sequence byte: system, component, message id, payload

    def _head(self, mlen: int) -> tuple[bytes, bytes, int, bytes, int]:
        """pymavlink's header for this payload length, cut around the sequence byte: (magic..
        compat, system..message id, the CRC state after len..compat), unsigned, then the
        signed prefix and its CRC state."""
        parts: list[Any] = []
        for incompat in (0, mavlink2.MAVLINK_IFLAG_SIGNED):
            header = mavlink2.MAVLink_header(
                self._msg_id,
                incompat_flags=incompat,
                compat_flags=0,
                mlen=mlen,
                seq=0,
                srcSystem=self._mav.srcSystem,
                srcComponent=self._mav.srcComponent,
            ).pack()
            parts += [header[:4], header[5:], mcrf4xx(header[1:4])]
        head = (parts[0], parts[1], parts[2], parts[3], parts[5])
        self._heads[mlen] = head
        return head

    def set(self, *values: Any) -> None:
        """The message's fields, in its ``*_encode`` argument order (``struct.error`` when a
        value does not fit its field, as pymavlink's pack raises)."""
        payload = self._pack_payload(*self._wire_order(values))
        payload = payload[: len(payload.rstrip(b"\x00")) or 1]
        head = self._heads.get(len(payload)) or self._head(len(payload))
        self._prefix, post, self._crc0, self._prefix_signed, self._crc0_signed = head
        self._rest = post + payload

    def pack(self) -> bytes:
        """The next frame at the link's sequence number, signed when the link signs."""
        signing = self._signing
        body = _SEQ[self._mav.seq] + self._rest
        if not signing.sign_outgoing:
            crc = mcrf4xx(self._crc_extra, mcrf4xx(body, self._crc0))
            return self._prefix + body + _CRC.pack(crc)
        crc = mcrf4xx(self._crc_extra, mcrf4xx(body, self._crc0_signed))
        stamp = signing.timestamp
        frame = (
            self._prefix_signed
            + body
            + _CRC.pack(crc)
            + _LINK_STAMP.pack(signing.link_id, stamp)[:7]
        )
        signature = _sha256(signing.secret_key + frame).digest()[:6]
        signing.timestamp = stamp + 1
        return frame + signature

    def send(self) -> None:
        """`pack`, write on the link's connection, then the link's sequence number and sent
        counters move (``MAVLink.send``)."""
        frame = self.pack()
        self._write(frame)
        mav = self._mav
        mav.seq = (mav.seq + 1) % 256
        mav.total_packets_sent += 1
        mav.total_bytes_sent += len(frame)
