"""`SitlProcess`: ``python -m sitl`` started from a config, its ports from its JSON line."""

from __future__ import annotations

import pytest

from groundstation.config import load_config
from groundstation.sim.sitl_process import SitlPorts, SitlProcess


def test_ports_come_from_the_json_line_and_point_a_config_at_the_child() -> None:
    config = load_config(None, ["sim.bar_mass=0.2"])
    with SitlProcess(config) as sitl:
        ports = sitl.ports
        assert set(ports.vehicles) == {"uav1", "uav2"} and ports.qtm
        assert len({*ports.vehicles.values(), ports.qtm}) == 3  # free ports, all different
        wired = sitl.flight_config(config, ["gcs.heartbeat_rate=2.0"])
    assert wired.mocap.source == "qualisys" and wired.mocap.qualisys.port == ports.qtm
    assert wired.vehicles[1].link == f"udpout:127.0.0.1:{ports.vehicles['uav2']}"
    assert wired.gcs.heartbeat_rate == 2.0 and wired.sim.bar_mass == 0.2
    assert sitl.child is None  # stopped


def test_a_child_that_does_not_start_is_a_one_line_error() -> None:
    with pytest.raises(RuntimeError, match=r"^python -m sitl exited with status 2"):
        SitlProcess(load_config(), ["--qtm-port", "none"], timeout=10.0).start()


def test_ports_without_qtm() -> None:
    line = '{"vehicles": {"uav1": {"sysid": 1, "host": "127.0.0.1", "port": 5}}, "qtm": null}'
    assert SitlPorts.from_json(line) == SitlPorts({"uav1": 5}, None)
