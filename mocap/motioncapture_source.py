"""Other mocap systems (Vicon, OptiTrack, VRPN, Qualisys, ...) through libmotioncapture
(`motioncapture` on PyPI), bridged onto the project's UDP pose stream.

libmotioncapture's Python binding holds the GIL while it blocks in `connect` and
`waitForNextFrame`, which would freeze every other thread of the ground station (found
with the emulated QTM: its server thread stalled during `connect`).  So it runs in its own
process, this module's `main`, and sends each frame with `mocap.udp.send_pose_frame`; the
loop reads it with `UdpPoseSource` (clock_offset=0 on the same host: both stamp with the
system-wide monotonic clock).  libmotioncapture gives no capture timestamp through Python,
so a frame's capture time is when `waitForNextFrame` returned (its latency is not seen).

    python -m mocap.motioncapture_source qualisys hostname=10.0.0.5 port=22222 \\
        --bodies bar uav1 uav2 --target 127.0.0.1:5600
"""

from __future__ import annotations

import argparse
import socket
import time
from collections.abc import Callable, Mapping, Sequence

import numpy as np

from mocap.frames import BodyPose
from mocap.udp import send_pose_frame

__all__ = ["main", "run_bridge"]


def run_bridge(
    system_type: str,
    params: Mapping[str, str],
    target: tuple[str, int],
    bodies: Sequence[str],
    clock: Callable[[], float] = time.monotonic,
    max_frames: int | None = None,
) -> int:
    """Forward libmotioncapture frames to `target` as UDP pose datagrams.

    system_type, params: as `motioncapture.connect` takes them (e.g. "vicon",
    {"hostname": ...}).  bodies: the rigid bodies forwarded (others are not sent; a body
    libmotioncapture does not report in a frame is sent as lost).  Returns frames sent.
    """
    import motioncapture  # optional dependency

    mc = motioncapture.connect(system_type, dict(params))
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sent = 0
    try:
        while max_frames is None or sent < max_frames:
            mc.waitForNextFrame()
            t = clock()
            seen = mc.rigidBodies
            poses = []
            for name in bodies:
                rb = seen.get(name)
                if rb is None:
                    poses.append(BodyPose(name, np.full(3, np.nan), np.full(4, np.nan), False))
                    continue
                r = rb.rotation
                q = np.array([r.x, r.y, r.z, r.w], dtype=float)
                poses.append(BodyPose(name, np.asarray(rb.position, float), q / np.linalg.norm(q)))
            sent += 1
            send_pose_frame(sock, target, sent, t, poses)
    finally:
        sock.close()
    return sent


def main(argv: Sequence[str] | None = None) -> int:
    """Command line: ``TYPE key=value ... --bodies NAME ... --target HOST:PORT``."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("type", help="libmotioncapture system: vicon, optitrack, qualisys, vrpn...")
    ap.add_argument("params", nargs="*", help="key=value connection parameters")
    ap.add_argument("--bodies", nargs="+", required=True)
    ap.add_argument("--target", default="127.0.0.1:5600", help="UDP pose receiver HOST:PORT")
    ap.add_argument("--frames", type=int, default=None, help="stop after this many")
    a = ap.parse_args(argv)
    host, port = a.target.rsplit(":", 1)
    params = dict(p.split("=", 1) for p in a.params)
    run_bridge(a.type, params, (host, int(port)), a.bodies, max_frames=a.frames)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
