"""`/loop/tick` (groundstation/logs/tick_record.py): what the recorder writes of a tick reads
back as the set-point and the supervisor's word the replay re-applies, in today's records and
in those of earlier versions (fewer fields)."""

from __future__ import annotations

import json

import numpy as np

from groundstation.logs.encode import dumps_record
from groundstation.logs.tick_record import (
    recorded_decision,
    recorded_setpoint,
    replayable,
    tick_latency,
    tick_message,
    tick_released,
    tick_still,
)

RELEASE = (1500, 1500, 1000, 1500) + (0,) * 14
VEHICLES = ("uav1", "uav2")


def _written(msg: dict) -> dict:
    """The record as a reader gets it: through the recorder's JSON."""
    return json.loads(dumps_record(msg))


def test_the_tick_record_reads_back_as_written() -> None:
    own = {"uav1": list(range(1100, 1118)), "uav2": list(range(1200, 1218))}
    sp = ([0.1, -0.2, 0.4], [0.0, 1.0, 0.0], [0.5, 0.0, -1.5], None)
    msg = _written(tick_message(2_500_000_000, 0.0012, False, True, False, own, sp))
    assert list(msg) == [
        "latency", "deadline_miss", "valid", "integrate", "released", "commands", "setpoint",
        "timestamp",
    ]  # fmt: skip
    assert msg["timestamp"] == {"sec": 2, "nsec": 500_000_000}
    assert replayable(msg) and tick_released(msg) and tick_latency(msg) == (0.0012, False)
    got = recorded_setpoint(2.5, msg)
    assert got.t == 2.5 and got.n_dot is None
    assert got.p.tolist() == sp[0] and got.n.tolist() == sp[1] and got.v.tolist() == sp[2]
    decision = recorded_decision(2.5, msg, RELEASE, VEHICLES)
    assert decision.integrate is False and decision.commands is not None
    assert [(c.vehicle, list(c.channels)) for c in decision.commands] == list(own.items())
    # the supervisor's word without its own commands: the law's went out, integrating or not
    msg = _written(tick_message(0, 0.006, True, True, True, None, (sp[0], sp[1], None, None)))
    assert not tick_released(msg) and tick_latency(msg) == (0.006, True)
    assert recorded_decision(0.0, msg, RELEASE, VEHICLES).commands is None
    assert tick_still(msg)  # valid, integrating, the law's commands, no set-point rate
    moving = _written(tick_message(0, 0.001, False, True, True, None, sp))
    assert not tick_still(moving)  # the set-point moves at v


def test_records_of_earlier_versions_read_with_their_defaults() -> None:
    oldest = {"latency": 0.001, "deadline_miss": False}  # latency and miss only
    assert not replayable(oldest) and not tick_released(oldest) and not tick_still(oldest)
    assert recorded_decision(1.0, oldest, RELEASE, VEHICLES).integrate is True
    # released before the commands were recorded: the RC released on every vehicle
    flagged = {**oldest, "valid": True, "integrate": False, "released": True,
               "setpoint": {"p": [0.0, 0.0, 0.4], "n": [0.0, 1.0, 0.0]}}  # fmt: skip
    decision = recorded_decision(1.0, flagged, RELEASE, VEHICLES)
    assert decision.integrate is False and decision.commands is not None
    assert [(c.vehicle, c.channels) for c in decision.commands] == [(v, RELEASE) for v in VEHICLES]
    sp = recorded_setpoint(1.0, flagged)
    assert sp.v is None and sp.n_dot is None and np.array_equal(sp.p, [0.0, 0.0, 0.4])
    assert tick_latency({})[1] is False and np.isnan(tick_latency({})[0])
