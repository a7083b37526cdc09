"""MAVLink 2 signing, verify first: a wrongly signed frame never moves a stream's timestamp.

pymavlink's ``MAVLink.check_signature`` (generator/mavgen_python.py, every generated dialect)
stores the frame's timestamp as the stream's ``(link_id, sysid, compid)`` timestamp *before*
it compares the signature. One forged frame with the victim's stream key and a timestamp at or
ahead of the real one then makes every genuine frame after it "old": the link goes silent and
the failsafe lands. `VerifyFirstSigning` wraps pymavlink's own check and puts the stream's
timestamp back when the check fails, so a timestamp is kept only from a frame whose signature
verified (what the MAVLink signing spec asks: "the timestamp is updated only for a message
with a valid signature"). Used by the ground station's links and the simulated vehicles.
"""

from __future__ import annotations

import base64
import binascii
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega

__all__ = ["SignedMAVLink", "VerifyFirstSigning", "read_signing_key"]

_ABSENT = object()


class VerifyFirstSigning:
    """Mixin before a pymavlink dialect's ``MAVLink``: `check_signature` verifies first."""

    signing: Any

    def check_signature(self, msgbuf: bytearray, srcSystem: int, srcComponent: int) -> bool:
        """pymavlink's check; on a reject the stream's stored timestamp is restored.

        The stream key is pymavlink's: the link id (byte -13 of a signed frame), the sender's
        system and component ids.
        """
        key = (msgbuf[-13], srcSystem, srcComponent)
        stamps = self.signing.stream_timestamps
        before = stamps.get(key, _ABSENT)
        ok: bool = super().check_signature(msgbuf, srcSystem, srcComponent)  # type: ignore[misc]
        if not ok:
            if before is _ABSENT:
                stamps.pop(key, None)
            else:
                stamps[key] = before
        return ok


class SignedMAVLink(VerifyFirstSigning, ardupilotmega.MAVLink):
    """The ardupilotmega MAVLink 2 parser/encoder with the verify-first signature check."""


def read_signing_key(path: Path) -> bytes:
    """The 32-byte MAVLink 2 secret key in `path`.

    Accepted formats: exactly 32 raw bytes; or text holding 64 hex digits; or text holding
    the base64 of 32 bytes (whitespace around the text ignored). Anything else raises
    ValueError naming the file (never printing its content).
    """
    data = Path(path).read_bytes()
    if len(data) == 32:
        return data
    text = data.strip()
    try:
        key = binascii.unhexlify(text) if len(text) == 64 else base64.b64decode(text, validate=True)
    except (binascii.Error, ValueError):
        key = b""
    if len(key) != 32:
        raise ValueError(f"{path}: not a signing key (need 32 raw bytes, 64 hex digits or base64)")
    return key
