"""`groundstation bench` at tiny sizes: the table's structure and its numbers (never timing
limits: those are reported, docs/benchmarks.md), against ``python -m sitl``."""

from __future__ import annotations

import math
import re

import pytest

from groundstation.bench.loop_wire import hold_mission, measure_loop_wire
from groundstation.bench.measure import run_bench

TINY = {
    "loop": 0.4, "sim": 1.0, "sim_rtf": 1.0, "replay": 1.0, "link_ticks": 30, "decode": 200,
    "rec": 0.5, "tognon": 0.2, "mc_runs": 1, "mem": 0.5, "mem_long": 1.5, "compile": 1,
}  # fmt: skip
AIMS = (
    "tick compute p50, 100 Hz",
    "fast simulation, 1 s experiment, with log",
    "fast simulation, 1 s experiment, no log",
    "link work per tick p50, both vehicles",
    "QTM frame decode",
    "replay speed, 1 s log",
    "recorder per tick, in the caller (CPU)",
    "Tognon simulation, 0.2 s",
    "Monte Carlo, 1000 runs (from a sample)",
    "30-min sim peak RSS over a 2-min one",
    "30-min sim log",
)
NUMBER = re.compile(r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?|nan|inf", re.IGNORECASE)


def test_the_loop_holds_the_missions_first_target(paper) -> None:
    _, mission = paper
    held = hold_mission(mission)
    assert len(held.targets) == 1 and held.targets[0].position == (0.0, 0.0, 0.4)
    assert held.disturbances == () and held.duration >= 1e6


def test_loop_over_loopback_flies_and_measures(paper) -> None:
    """The flight loop on the wire at 200 Hz: nearly every frame makes a tick that sends
    both overrides, the supervisor sees a healthy system (stays in fly), percentiles order."""
    config, mission = paper
    r = measure_loop_wire(config, mission, 200.0, duration=0.6, warmup=0.3)
    assert r.state == "fly"
    assert 0.5 * 200 * 0.6 <= r.ticks <= 1.2 * 200 * 0.6
    assert 0 < r.latency_p50 <= r.latency_p99 <= r.latency_max
    for part in (r.handoff_p50, r.compute_p50, r.send_p50, r.wire_p50):
        assert math.isfinite(part) and part > 0
    # the split accounts for the latency: handoff + compute + send <= the whole tick
    assert r.handoff_p50 + r.compute_p50 + r.send_p50 <= 1.5 * r.latency_p50
    assert r.deadline == pytest.approx(min(config.supervisor.deadline, 1 / 200.0))
    assert r.missed == 0  # loopback TCP loses nothing


@pytest.mark.slow
def test_bench_table(paper) -> None:
    config, mission = paper
    text = run_bench(config, mission, quick=True, echo=None, sizes=TINY)
    text, aims = text.split("\n\n")
    lines = text.splitlines()
    assert "CPUs" in lines[0] and "load average" in lines[0]
    assert lines[1].split()[:2] == ["measurement", "value"] and "what this means" in lines[1]
    assert set(lines[2]) == {"-"}
    head = lines[1]
    cols = [head.index(h) for h in ("value", "unit", "what this means")]
    rows = lines[3:]
    names = [r[: cols[0]].strip() for r in rows]
    for rate in (100, 200, 500):
        assert f"loop tick latency, {rate} Hz: p50 / p99 / max" in names
        assert f"deadline misses, {rate} Hz" in names
    for expected in (
        "fast simulation RTF, no log",
        "fast simulation RTF, with log",
        "link work per tick: p50 / p99",
        "link work per tick, signed: p50 / p99",
        "link work per tick, forwarding: p50 / p99 / mean",
        "forward relay per message",
        "mocap decode per frame, QTM",
        "mocap receive+decode per frame, UDP",
        "replay speed",
        "recorder per tick, inline",
        "recorder per tick, thread",
        "recorder per tick, process",
        "recorder per tick, process, threaded (flight)",
        "loop tick latency, 100 Hz, live client: p50 / p99",
        "loop tick latency, 100 Hz, forwarding: p50 / p99 / max",
        "log size, 30 min at the mocap rate",
        "plant kernels: first run / cached",
        "Tognon simulation RTF",
        "Monte Carlo, 1000 runs (from a sample)",
        "Monte Carlo per run: setup + flight",
        "sim peak RSS growth",
        "sim log size, 30 min",
    ):
        assert expected in names
    for row, name in zip(rows, names, strict=True):
        value = row[cols[0] : cols[1]].strip()
        unit = row[cols[1] : cols[2]].strip()
        meaning = row[cols[2] :].strip()
        if meaning.startswith("skipped: groundstation bench --firmware"):  # not asked for
            assert name == "firmware lockstep" and value == "-", row
            continue
        assert value and unit and meaning, row
        numbers = [float(x) for x in NUMBER.findall(value)]
        assert numbers and all(math.isfinite(x) for x in numbers), row
        # a peak RSS may come out a page smaller in the longer of two processes
        assert name == "sim peak RSS growth" or all(x >= 0 for x in numbers), row
        if "live client" in name:  # the log teed to a subscribed Foxglove client
            p50, p99 = numbers
            assert 0 < p50 <= p99
            received = re.search(r"\((\d+) messages received", meaning)
            assert received and int(received.group(1)) > 0, row
        elif "latency" in name:
            p50, p99, mx = numbers
            assert 0 < p50 <= p99 <= mx
        elif "misses" in name:
            misses, ticks = numbers
            assert misses <= ticks and ticks > 0
        elif name == "sim peak RSS growth":
            pass
        elif not name.startswith("frames"):
            assert all(x > 0 for x in numbers), row
    replay = rows[names.index("replay speed")]
    assert "commands identical: yes" in replay
    # the aims: each one measured, its aim beside it, and whether it is met
    head, rule, *table = aims.splitlines()
    assert head.split()[:3] == ["aim", "measured", "target"] and head.endswith("met")
    assert set(rule) == {"-"}
    assert [r[: head.index("measured")].strip() for r in table] == list(AIMS)
    for r in table:
        measured, aim = r[head.index("measured") : head.index("met")].split("  ", 1)
        assert math.isfinite(float(measured.split()[0])), r
        op, target, _unit = aim.split()
        assert op in ("<", ">=") and float(target) > 0, r
        assert r.split()[-1] in ("yes", "NO"), r
