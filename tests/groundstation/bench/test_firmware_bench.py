"""`groundstation bench --firmware PATH`'s rows: the firmware world's step, headroom,
real-time factor and each firmware's lockstep wait, measured with two real ArduPilot
processes (numbers reported, never judged on time); without a binary, one row saying how."""

from __future__ import annotations

import pytest

from groundstation.bench.firmware_lockstep import firmware_rows
from groundstation.config import load_config
from tests.support.firmware import arducopter_binary, firmware_processes

CONFIG = load_config(None, [])


def test_without_a_binary_the_row_says_how_to_measure() -> None:
    assert firmware_rows(CONFIG, None, 1.0) == [
        ("firmware lockstep", "-", "", "skipped: groundstation bench --firmware PATH")
    ]


@pytest.mark.slow
@pytest.mark.xdist_group("firmware")
def test_two_firmwares_step_the_world_and_each_row_has_its_number() -> None:
    rows = firmware_rows(CONFIG, arducopter_binary(), 4.0)
    names = [r[0] for r in rows]
    assert names == [
        "firmware world step p50",
        "firmware headroom",
        "firmware real-time factor",
        "firmware 1 lockstep wait p50",
        "firmware 2 lockstep wait p50",
    ]
    steps = int(rows[0][3].rsplit("(", 1)[1].split()[0])
    assert steps > 0  # the firmwares sent their frames and the world answered
    assert float(rows[0][1]) > 0.0 and float(rows[2][1]) > 0.0
    assert firmware_processes() == []
