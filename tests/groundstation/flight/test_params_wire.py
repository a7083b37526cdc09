"""A vehicle set up differently from the config, over the wire against `python -m sitl`:
`fly` refuses it before arming with one line per mismatch naming both values, and
`groundstation params` lists, diffs and saves its parameters."""

from __future__ import annotations

from pathlib import Path

import pytest

from groundstation.config import load_mission
from groundstation.flight.params import read_param_file, run_params_command
from groundstation.flight.sequence import fly
from tests.support.wire import WireSim

pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("wire")]

MISMATCH = ["sim.vehicles.0.params.MOT_THST_HOVER=0.35", "sim.vehicles.1.params.RC1_MIN=982"]


def test_mismatched_vehicles_fail_the_preflight_and_params_lists_them(tmp_path: Path) -> None:
    with WireSim(MISMATCH) as wire:
        config = wire.config()
        lines: list[str] = []
        result = fly(
            config,
            load_mission(config.mission_path()),
            tmp_path / "f.mcap",
            yes=True,
            echo=lines.append,
            max_duration=5.0,
        )
        shown: list[str] = []
        code = run_params_command(config, write=tmp_path / "params", echo=shown.append)
    assert result.exit_code == 1 and result.ticks == 0
    fails = [s for s in lines if s.startswith("FAIL")]
    assert fails == [
        "FAIL  param uav1           MOT_THST_HOVER: config 0.5, vehicle 0.35 "
        "(changes the force map)",
        "FAIL  param uav2           RC1_MIN: config 1100, vehicle 982 (changes the force map)",
    ]
    assert lines[-1] == "pre-flight checks failed: not arming"
    assert not any("arming" in s and "not arming" not in s for s in lines)
    # groundstation params: the table (vehicle, config, default), the findings, the overrides
    assert code == 1
    text = "\n".join(shown)
    assert "MOT_THST_HOVER         0.35        0.5       0.35  ! config" in text
    assert "RC1_MIN                 982       1100       1100  ! config" in text
    assert "config from uav1: --set vehicles.0.hover_throttle=0.35" in text
    assert "config from uav2: --set vehicles.1.rc.roll.min=982" in text
    saved = read_param_file(tmp_path / "params" / "uav1.param")
    assert saved["MOT_THST_HOVER"] == pytest.approx(0.35)
    assert read_param_file(tmp_path / "params" / "uav2.param")["RC1_MIN"] == 982
