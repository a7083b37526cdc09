"""libmotioncapture (the `motioncapture` package) against the emulated QTM, through the
bridge process mocap.motioncapture_source onto the UDP pose stream."""

from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from mocap.udp import UdpPoseSource
from sitl.wire.qtm_server import QtmServer

pytest.importorskip("motioncapture")

ROOT = Path(__file__).resolve().parents[2]
S = math.sqrt(0.5)
POSES = {
    "Bar-QTM": ((1.0, 0.5, 1.25), (0.0, 0.0, S, S)),
    "cf2": ((-0.5, 2.0, 0.75), (S, 0.0, 0.0, S)),
}


def test_libmotioncapture_reads_the_emulator_through_the_bridge():
    """libmotioncapture speaks protocol 1.19 (old 6D parameter layout), streams 6DEuler and
    3DNoLabels over UDP port 6734 and connects to its base port + 1."""
    srv = QtmServer(("cf2", "Bar-QTM", "cf1"), lambda t: POSES, port=0).start()
    src = UdpPoseSource(body_names={"bar": "Bar-QTM", "uav1": "cf1", "uav2": "cf2"})
    try:
        host, port = src.address
        cmd = [
            sys.executable,
            "-m",
            "mocap.motioncapture_source",
            "qualisys",
            "hostname=127.0.0.1",
            f"port={srv.port - 1}",
            "--bodies",
            "Bar-QTM",
            "cf1",
            "cf2",
            "--target",
            f"{host}:{port}",
            "--frames",
            "20",
        ]
        env = dict(os.environ, PYTHONPATH=str(ROOT))
        subprocess.run(cmd, env=env, timeout=30, check=True, cwd=ROOT)
        frames = src.receive()
    finally:
        src.close()
        srv.stop()
    assert len(frames) == 20
    assert [f.frame_number for f in frames] == list(range(1, 21))
    for f in frames:
        assert not f.body("uav1").valid  # NaN in QTM: libmotioncapture omits it
        for name, qtm in (("bar", "Bar-QTM"), ("uav2", "cf2")):
            b = f.body(name)
            p, q = POSES[qtm]
            np.testing.assert_allclose(b.position, p, atol=1e-6)
            # float32 Euler degrees -> quaternion: a few 1e-7 of error
            assert min(np.abs(b.orientation - q).max(), np.abs(b.orientation + q).max()) < 1e-5
