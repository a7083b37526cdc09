"""The firmware's JSON physics interface (sitl/firmware/json_link.py) over a real UDP socket:
the servo frame as SIM_JSON.cpp sends it, the reply as its parser reads it, a malformed
datagram counted and dropped."""

from __future__ import annotations

import json
import select
import socket
import struct

from sitl.firmware.json_link import MAGIC, JsonPort, parse_servo, sensor_json


def test_servo_frames_and_replies_on_the_wire() -> None:
    port = JsonPort()
    fw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    fw.bind(("127.0.0.1", 0))
    try:
        pwm = [1100 + 10 * i for i in range(16)]
        fw.sendto(b"garbage", ("127.0.0.1", port.port))
        fw.sendto(struct.pack("<HHI16H", MAGIC, 800, 7, *pwm), ("127.0.0.1", port.port))
        select.select([port], [], [], 2.0)
        frame = port.receive()
        assert frame is not None and (frame.rate, frame.count, list(frame.pwm)) == (800, 7, pwm)
        assert port.malformed == 1 and port.frames == 1
        port.reply(sensor_json(0.5, (0.1, -0.2, 0.3), (0, 0, -9.81), (1, 2, -3), (0, 0, 0),
                               (1, 0, 0, 0)))  # fmt: skip
        fw.settimeout(2.0)
        data = fw.recv(4096)
    finally:
        fw.close()
        port.close()
    # framed by newlines, no spaces in arrays (the firmware's minimal parser)
    assert data.startswith(b"\n") and data.endswith(b"\n") and b" " not in data
    reply = json.loads(data)
    assert reply["timestamp"] == 0.5 and reply["imu"]["gyro"] == [0.1, -0.2, 0.3]
    assert reply["position"] == [1, 2, -3] and reply["quaternion"] == [1, 0, 0, 0]
    assert parse_servo(struct.pack("<HHI16H", MAGIC + 1, 800, 7, *pwm)) is None
