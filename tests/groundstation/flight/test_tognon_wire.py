"""Tognon et al.'s admittance law flown by `fly` over the wire against `python -m sitl` (the
elastic-cable world on the floor): lift-off by the law's own transport (19) from where the
vehicles stand, the held target, the levelled landing; t_L = 1.5 N against the fast
simulation, t_L = -1 N into the mirrored equilibrium X- of Theorem 3 (docs/tognon.md)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from groundstation.analysis.tognon import LoadPose, equilibria
from groundstation.config import load_config, load_mission
from groundstation.control.admittance import admittance_params
from groundstation.logs.replay import replay_log
from groundstation.sim.rigid import run_simulation
from sitl.paths import configs_dir
from tests.support.wire import WireSim, fly_wire, log_events

pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("wire")]

CONFIG = configs_dir() / "tognon_table1.yaml"
LIFTED = configs_dir() / "missions" / "tognon_lifted.yaml"
LIFTOFF = 20.0  # s: transport_time (10 s) + settle (10 s), `admittance_liftoff_mission`


class BarTrack:
    """The estimated bar pose of every valid tick, (t, p, n), from the first tick."""

    def __init__(self) -> None:
        self.rows: list[tuple[float, np.ndarray, np.ndarray]] = []
        self.t0: float | None = None

    def __call__(self, tick) -> None:
        self.t0 = tick.t if self.t0 is None else self.t0
        if tick.state.valid:
            self.rows.append((tick.t - self.t0, tick.state.p.copy(), tick.state.n.copy()))

    def at(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """The pose at the last tick at or before t (s from the first tick)."""
        row = [r for r in self.rows if r[0] <= t][-1]
        return row[1], row[2]


def _landed(result, log: Path) -> None:
    assert result.exit_code == 0
    events = log_events(log)
    assert any(e["message"] == "bar on the floor: vehicles land" for e in events), events
    assert not any(e["level"] >= 4 for e in events), events  # no error event: no failsafe


def test_admittance_flight_lifts_off_holds_table1_and_lands(tmp_path: Path) -> None:
    """t_L = 1.5 N, the Table I pose: from the floor to the pose and back; 20 s into the held
    target the estimated load error is within 2 cm of the fast simulation's at its end
    (0.8 mm from 0.3 m, 23 deg off: both sit at the mocap-noise floor)."""
    duration = LIFTOFF + 20.0
    track = BarTrack()
    with WireSim(path=CONFIG) as wire:
        config, result, log = fly_wire(wire, tmp_path, observers=(track,), duration=duration)
    _landed(result, log)
    mission = load_mission(config.mission_path())
    target = np.asarray(mission.targets[0].position)
    p, n = track.at(duration - 0.5)
    wire_error = float(np.linalg.norm(p - target))
    fast = run_simulation(load_config(CONFIG), mission, log_path=tmp_path / "fast.mcap")
    fast_error = fast.phases[-1].position_error
    print(f"t_L = 1.5 N: load error wire {wire_error * 1e2:.2f} cm, fast {fast_error * 1e2:.2f} cm")
    assert wire_error < 0.02 and abs(wire_error - fast_error) < 0.02, (wire_error, fast_error)
    desired = LoadPose.from_euler(target, *mission.targets[0].euler_zyx)
    assert np.degrees(np.arccos(min(1.0, float(n @ desired.axis)))) < 1.0
    heights = [float(r[1][2]) for r in track.rows]
    assert heights[0] < 0.05 and max(heights) > 0.15  # from the floor, up to 0.2 m
    assert heights[-1] < 0.08  # down again
    # the log's config has the law's start ("rest"): a replay recomputes the same commands
    same = replay_log(log, out=tmp_path / "same.mcap", progress=False, commands_only=True)
    assert same.identical and same.ticks > 3000


def test_negative_internal_force_turns_the_load_over_in_flight(tmp_path: Path) -> None:
    """t_L = -1 N, Table I's attitude 1 m up (its X- lies above the floor): the load turns
    over to the mirrored equilibrium of Theorem 3 (0.87 m from the desired pose, axis
    reversed), within 5 cm and 5 deg; then the pair lands. The turn-over swings the beam
    about B_1 through the vertical: the supervisor's bar-pitch and cable-angle limits (a
    real flight's, 69 and 57 deg) are lifted for this dry run of an unstable law."""
    t_L = -1.0
    duration = LIFTOFF + 40.0
    track = BarTrack()
    mission = load_mission(LIFTED)
    overrides = [
        f"controller.admittance.internal_force={t_L}",
        "supervisor.max_bar_pitch=1.5707",
        "supervisor.max_cable_angle=3.14",
    ]
    with WireSim(overrides, path=CONFIG) as wire:
        config, result, log = fly_wire(
            wire,
            tmp_path,
            observers=(track,),
            duration=duration,
            mission=mission,
            allow_unstable=True,
        )
    _landed(result, log)
    first = mission.targets[0]
    desired = LoadPose.from_euler(np.asarray(first.position), *first.euler_zyx)
    _, mirrored = equilibria(admittance_params(config), desired, t_L)
    p, n = track.at(duration - 0.5)
    print(f"t_L = -1 N: load at {np.round(p, 3)}, X- at {np.round(mirrored.pose.position, 3)}")
    assert float(np.linalg.norm(p - mirrored.pose.position)) < 0.05
    assert np.degrees(np.arccos(min(1.0, float(n @ mirrored.pose.axis)))) < 5.0
