"""`fly`'s start: what it opened is closed again when opening the mocap source fails."""

from __future__ import annotations

import socket
from pathlib import Path

from groundstation.config import load_config, load_mission
from groundstation.flight.sequence import fly


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_fly_closes_the_links_when_the_mocap_source_cannot_open(tmp_path: Path) -> None:
    ports = [_free_udp_port(), _free_udp_port()]
    config = load_config(
        None,
        [
            f"vehicles.0.link=udpin:127.0.0.1:{ports[0]}",  # links that bind their port
            f"vehicles.1.link=udpin:127.0.0.1:{ports[1]}",
            "mocap.source=sim",  # not a flight source: opening it fails
        ],
    )
    said: list[str] = []
    result = fly(config, load_mission(config.mission_path()), tmp_path / "f.mcap", echo=said.append)
    assert result.exit_code == 1
    assert said == [
        "cannot open the mocap source: mocap.source 'sim' cannot fly (use qualisys or udp)"
    ]
    for port in ports:  # both links' sockets were closed: their ports bind again
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.bind(("127.0.0.1", port))
