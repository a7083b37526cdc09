"""`groundstation identify` on `sim` logs whose truth differs from the config:
each estimate against the known truth, the warm start from its patch, the pre-flight
warning, and the messages for logs that lack a hover or a transition."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from groundstation.analysis.identification.flight_data import load_flight
from groundstation.analysis.identification.patch import load_patch, patch_overrides, write_patch
from groundstation.analysis.identification.preflight import (
    integral_settling,
    previous_integral_warning,
)
from groundstation.analysis.identification.results import Identification
from groundstation.analysis.identify import identify
from groundstation.cli import main
from groundstation.config import load_config

# a hover, two transitions that swing the cables, and a long hover (60 s)
MISSION = """duration: 60.0
targets:
  - {t: 0.0, position: [0.0, 0.0, 0.4], direction: [0.0, 1.0, 0.0]}
  - {t: 20.0, position: [0.5, 0.0, 0.5]}
  - {t: 28.0, position: [-0.3, 0.0, 0.4]}
  - {t: 36.0, position: [0.0, 0.0, 0.4]}
"""
HOVER_ONLY = """duration: 30.0
targets:
  - {t: 0.0, position: [0.0, 0.0, 0.4], direction: [0.0, 1.0, 0.0]}
"""
NO_HOVER = """duration: 30.0
targets:
  - {t: 0.0, position: [0.0, 0.0, 0.4], direction: [0.0, 1.0, 0.0]}
  - {t: 3.0, position: [0.4, 0.0, 0.4]}
  - {t: 8.0, position: [-0.4, 0.0, 0.5]}
  - {t: 13.0, position: [0.4, 0.0, 0.4]}
  - {t: 18.0, position: [-0.4, 0.0, 0.5]}
  - {t: 23.0, position: [0.0, 0.0, 0.4]}
"""
TRUE_HOVER = 0.5  # MOT_THST_HOVER of the simulated firmware
# the config believes 10 % more; the law assumes no bar (controller.bar_mass 0, the
# paper's), the true bar is 0.33 kg (sim.bar_mass), the battery loses 2 %/min
# A wrong map's sag, as the fast sim starts airborne where fly lifts off: flown on P&D's
# airborne plant (no floor) with the geofence opened, so the supervisor, which would land
# the bar's first sag, lets identify see the flight.
UNFENCED = [
    "sim.floor=null",
    "supervisor.geofence_min=[-1000.0, -1000.0, -1000.0]",
    "supervisor.geofence_max=[1000.0, 1000.0, 1000.0]",
]
# a hover throttle configured 10 % high
WRONG = ["vehicles.0.hover_throttle=0.55", "vehicles.1.hover_throttle=0.55", *UNFENCED]


def _truth(hover: float = TRUE_HOVER) -> list[str]:
    v = f"{{params: {{MOT_THST_HOVER: {hover}}}}}"
    return [f"sim.vehicles=[{v}, {v}]"]


def _sim(mission: Path, log: Path, overrides: list[str], extra: tuple[str, ...] = ()) -> Path:
    args = ["sim", "--mission", str(mission), "--log", str(log), *extra]
    for o in overrides:
        args += ["--set", o]
    assert main(args) == 0
    return log


@pytest.fixture(scope="module")
def missions(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("missions")
    out = {}
    for name, text in (("main", MISSION), ("hover", HOVER_ONLY), ("moving", NO_HOVER)):
        out[name] = d / f"{name}.yaml"
        out[name].write_text(text)
    return out


@pytest.fixture(scope="module")
def wrong_log(missions: dict[str, Path], tmp_path_factory: pytest.TempPathFactory) -> Path:
    log = tmp_path_factory.mktemp("logs") / "wrong.mcap"
    return _sim(missions["main"], log, [*WRONG, *_truth()])


@pytest.fixture(scope="module")
def ident(wrong_log: Path) -> Identification:
    return identify([wrong_log])


def _covers(ident: Identification, name: str, truth: float, tol: float) -> float:
    e = ident.get(name)
    assert e.value is not None and e.interval is not None, (name, e.note)
    err = abs(e.value - truth)
    assert err <= tol, (name, e.value, truth)
    assert err <= e.interval, (name, e.value, e.interval, truth)  # the stated 95 % covers
    return e.value


def test_bar_mass_both_ways_and_hover_throttle(ident: Identification) -> None:
    """Done when: true bar 0.33 kg, law 0 kg, hover throttle configured 10 % wrong: the bar
    within 0.03 kg by both methods and the hover throttle within 2 %, intervals covering."""
    m_force = _covers(ident, "bar mass (force balance)", 0.33, 0.03)
    m_t5 = _covers(ident, "bar mass (Theorem 5)", 0.33, 0.03)
    assert abs(m_force - m_t5) < 0.03  # the two ways agree
    for k in (1, 2):
        h = _covers(ident, f"uav{k} hover throttle", TRUE_HOVER, 0.02 * TRUE_HOVER)
        assert ident.get(f"uav{k} hover throttle").config == 0.55
        assert abs(h - 0.55) > 0.04  # it moved off the wrong belief
    # the curve's shape is not excited by a hover: thrust_max is not claimed
    assert ident.get("uav1 thrust max").value is None
    assert "spread" in ident.get("uav1 thrust max").note


def test_battery_drift_two_ways(ident: Identification) -> None:
    """sim.battery loses 2 %/min: the force model's estimate covers it; the integral's
    drift (mapped through the identified curve) is within 10 %."""
    _covers(ident, "thrust loss (force model)", 0.02, 0.002)
    e = ident.get("thrust loss (integral drift)")
    assert e.value is not None and abs(e.value - 0.02) < 0.002


def test_mocap_and_attitude_loop(ident: Identification) -> None:
    """Latency 7 ms (sim.mocap.latency), noise 0.5 mm / 2 mrad, k_theta 6 1/s (the sim's)."""
    assert ident.get("mocap latency").value == pytest.approx(0.007, abs=1e-6)
    assert ident.get("mocap position noise").value == pytest.approx(0.0005, rel=0.1)
    assert ident.get("mocap angle noise").value == pytest.approx(0.002, rel=0.1)
    assert ident.get("attitude gain k_theta").value == pytest.approx(6.0, rel=0.1)
    assert 0.8 < ident.get("lean gain (steady)").value < 1.05


def test_patch_warm_start_and_preflight_warning(
    ident: Identification, wrong_log: Path, missions: dict[str, Path], tmp_path: Path
) -> None:
    """Done when: a second sim with the patch applied starts its integral within 5 % of its
    steady value (the wrong config started it > 40 % off); the pre-flight check warns on the
    wrong flight's log and not on the patched one."""
    patch = tmp_path / "patch.yaml"
    write_patch(ident, patch)
    sets = load_patch(patch)
    assert sets == patch_overrides(ident)
    assert any(s.startswith("controller.integral_init_bar_mass=") for s in sets)
    assert any(s.startswith("vehicles.0.hover_throttle=") for s in sets)
    log2 = _sim(missions["main"], tmp_path / "patched.mcap", [*WRONG, *_truth(), *sets])

    def start_vs_steady(log: Path) -> np.ndarray:
        d = load_flight(log)
        sel = (d.t > 8.0) & (d.t < 20.0)  # the first hover, settled (if it settles)
        first = np.flatnonzero(np.isfinite(d.xi[0]))[0]
        out = []
        for i in (0, 1):
            _, intercept = np.polyfit(d.t[sel], d.xi[i, sel], 1)  # battery: a ramp
            out.append(abs(d.xi[i, first] - intercept) / abs(intercept))
        return np.array(out)

    assert np.all(start_vs_steady(log2) < 0.05)
    assert np.all(start_vs_steady(wrong_log) > 0.4)
    # both flights together (each log's PWM read with its own config): one vehicle truth
    both = identify([wrong_log, log2])
    assert both.get("uav1 hover throttle").config == 0.55  # compared with the first log's
    for name, truth, tol in (
        ("uav1 hover throttle", TRUE_HOVER, 0.01),
        ("uav2 hover throttle", TRUE_HOVER, 0.01),
        ("bar mass (force balance)", 0.33, 0.03),
    ):
        e = both.get(name)
        assert e.value is not None and abs(e.value - truth) < tol
        assert e.interval < ident.get(name).interval  # more data, a narrower interval
    flights = tmp_path / "logs"
    flights.mkdir()
    config = load_config(None, [f"recorder.directory={flights}"])
    assert previous_integral_warning(config) == (False, "no previous flight log")
    shutil.copy(wrong_log, flights / "fly-1.mcap")
    warn, detail = previous_integral_warning(config)
    assert warn and "identify" in detail
    start, settled, bound = integral_settling(flights / "fly-1.mcap")
    assert abs(settled - start) > config.supervisor.integral_warning * bound
    shutil.copy(log2, flights / "fly-2.mcap")  # newer: the previous flight
    warn, detail = previous_integral_warning(config)
    assert not warn and "fly-2" in detail
    (flights / "fly-3.mcap").write_bytes(b"not a log")  # a torn log: no verdict, no crash
    warn, detail = previous_integral_warning(config)
    assert not warn and "fly-3.mcap: not readable" in detail


def test_too_short_or_without_hover_says_what_is_missing(
    missions: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A 5 s log, a hover without transition and transitions without hover: the estimates
    they cannot support are None with a note naming what the log lacks."""
    short = _sim(missions["main"], tmp_path / "short.mcap", WRONG, ("--duration", "5"))
    a = identify([short])
    for name in ("uav1 hover throttle", "bar mass (force balance)", "bar mass (Theorem 5)"):
        e = a.get(name)
        assert e.value is None and "needs >= 10 s" in e.note
    assert "needs" in a.get("thrust loss (integral drift)").note
    assert main(["identify", str(short)]) == 0
    out = capsys.readouterr().out
    assert "needs >= 10 s of tracked flight" in out and "nothing identified" in out

    hover = identify([_sim(missions["hover"], tmp_path / "hover.mcap", [])])
    e = hover.get("bar mass (force balance)")
    assert e.value is None and "horizontal transition" in e.note
    assert hover.get("mocap latency").value is not None  # what a hover does support

    moving = identify([_sim(missions["moving"], tmp_path / "moving.mcap", [])])
    e = moving.get("bar mass (Theorem 5)")
    assert e.value is None and "still set-point" in e.note
    assert moving.get("bar mass (force balance)").value is not None


def test_cli_writes_the_patch(wrong_log: Path, tmp_path: Path, capsys) -> None:
    out = tmp_path / "p.yaml"
    assert main(["identify", str(wrong_log), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "bar mass (force balance)" in text and "--set vehicles.0.hover_throttle=" in text
    assert load_patch(out)
    assert main(["identify", str(tmp_path / "missing.mcap")]) == 2
    (tmp_path / "torn.mcap").write_bytes(b"not a log")
    assert main(["identify", str(tmp_path / "torn.mcap")]) == 2  # one line, no traceback
    assert "not a readable MCAP log" in capsys.readouterr().err


@pytest.mark.slow
@pytest.mark.parametrize(
    ("hover_cfg", "bar", "loss", "latency"),
    [(0.575, 0.33, 0.0, 0.02), (0.425, 0.6, 0.01, 0.0)],
)
def test_other_truths(
    missions: dict[str, Path],
    tmp_path: Path,
    hover_cfg: float,
    bar: float,
    loss: float,
    latency: float,
) -> None:
    """Hover throttle configured +15 % / -15 %, bar 0.33 / 0.6 kg, thrust loss 0 / 1 %/min,
    mocap latency 20 / 0 ms: recovered within the stated intervals. With a 15 % wrong map
    the warm-started integral is far from its steady value and the vertical motion diverges
    (docs/control.md: the integral must start near it), so no hover settles: Theorem 5 and the drift
    say so instead of a number, and the force balance still weighs the bar."""
    sets = [
        f"vehicles.0.hover_throttle={hover_cfg}",
        f"vehicles.1.hover_throttle={hover_cfg}",
        f"sim.bar_mass={bar}",
        f"controller.integral_init_bar_mass={bar}",
        f"sim.battery.thrust_loss_per_minute={loss}",
        f"sim.mocap.latency={latency}",
        *_truth(),
        *UNFENCED,  # the divergence identify must see
    ]
    ident = identify([_sim(missions["main"], tmp_path / "x.mcap", sets, ("--allow-unstable",))])
    _covers(ident, "bar mass (force balance)", bar, 0.03)
    for name in ("bar mass (Theorem 5)", "thrust loss (integral drift)"):
        e = ident.get(name)
        assert e.value is None and "settled" in e.note
    for k in (1, 2):
        e = ident.get(f"uav{k} hover throttle")
        assert e.value is not None and e.interval is not None
        assert abs(e.value - TRUE_HOVER) <= e.interval
    _covers(ident, "thrust loss (force model)", loss, 0.002)
    assert ident.get("mocap latency").value == pytest.approx(latency, abs=1e-6)
    if hover_cfg < TRUE_HOVER:  # this flight's climb and fall span the throttle curve
        for k in (1, 2):
            _covers(ident, f"uav{k} thrust max", 32.0, 5.0)
