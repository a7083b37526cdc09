"""What a vehicle link reports (`LinkHealth`, built each tick for the supervisor) and how it
fails (`LinkError`); the links are groundstation/flight/links.py.
"""

from __future__ import annotations

from dataclasses import dataclass

from groundstation.signals import direct_init

__all__ = ["LinkError", "LinkHealth"]


class LinkError(RuntimeError):
    """A vehicle refused a command or did not answer; the message names the vehicle."""


@direct_init  # built for each link every tick (the supervisor reads it)
@dataclass(frozen=True)
class LinkHealth:
    """One vehicle link's health, on our clock.

    heartbeat_age, last_message_age: s since the last vehicle HEARTBEAT / any message from
    the vehicle (inf before the first).  packets_received: messages from the vehicle.
    packets_lost: from gaps in the MAVLink sequence numbers.  loss_ratio: lost / (lost +
    received).  armed, mode: from the last HEARTBEAT.  battery_voltage: V, from SYS_STATUS.
    attitude: (roll, pitch, yaw) rad from ATTITUDE, ArduPilot's NED/FRD convention.
    signature_rejects: messages dropped for a missing or wrong signature (signing on).
    bad_data: bytes that did not parse as MAVLink (counted and dropped).
    io_errors: transport errors (a radio unplugged, a refused datagram) caught on send or
    receive: the loop goes on, and the heartbeat age tells the supervisor the link is gone.
    foreign_datagrams: UDP datagrams from an address other than the link's peer (dropped).
    other_sysid: messages from a system other than the vehicle (dropped).
    """

    heartbeat_age: float
    last_message_age: float
    packets_received: int
    packets_lost: int
    loss_ratio: float
    armed: bool
    mode: str
    battery_voltage: float | None
    attitude: tuple[float, float, float] | None
    signature_rejects: int = 0
    bad_data: int = 0
    io_errors: int = 0
    foreign_datagrams: int = 0
    other_sysid: int = 0
