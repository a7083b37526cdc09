"""The simulated firmware's GCS and battery failsafes (sitl/model/arducopter_firmware.py) and
the battery judgement both ends share (sitl/model/battery_monitor.py), on a manual clock:
ArduCopter/events.cpp ``failsafe_gcs_check``, ``failsafe_gcs_on_event``,
``handle_battery_failsafe``; libraries/AP_BattMonitor ``update_failsafes``, ``check_failsafes``."""

from __future__ import annotations

import pytest

from sitl.model.arducopter_firmware import BATTERY_READ_PERIOD, GCS_CHECK_PERIOD, CopterFirmware
from sitl.model.arducopter_vehicle import receiver_channels
from sitl.model.battery_monitor import CRITICAL, LOW, NONE, BatteryFailsafe, BatteryLimits

NEUTRAL = (1500, 1500, 1100, 1500) + (0,) * 14
CLIMB = (1500, 1500, 1600, 1500) + (0,) * 14
STEP = 0.002  # s: the world's physics step feeds the pack voltage this often


class Flight:
    """A `CopterFirmware` stepped on a manual clock: overrides at 50 Hz (`sticks`, or none),
    the pack voltage every physics step, the GCS seen with each override or `heartbeat`."""

    def __init__(self, params: dict | None = None, receiver: bool = False) -> None:
        table = dict(params or {})
        rx = receiver_channels({"RCMAP_ROLL": 1, "RCMAP_PITCH": 2, "RCMAP_THROTTLE": 3,
                                "RCMAP_YAW": 4}, {"roll": 1500, "pitch": 1500, "throttle": 1500,
                                                  "yaw": 1500}) if receiver else None  # fmt: skip
        self.t = 100.0
        self.fw = CopterFirmware(table, rx, now=self.t)
        self.volts = 12.4
        self.texts: list[str] = []
        self._next_rc = self.t

    def run(self, seconds: float, sticks=NEUTRAL, on_ground: bool = True, heartbeat=False):
        for _ in range(round(seconds / STEP)):
            self.t += STEP
            self.fw.battery_sample(self.volts)
            if self.t >= self._next_rc - 1e-9:
                self._next_rc += 0.02
                if sticks is not None:
                    self.fw.rc_override(sticks, self.t)
                if sticks is not None or heartbeat:
                    self.fw.gcs_seen(self.t)
            self.fw.update(self.t, on_ground, 0.0 if on_ground else 1.5)
            self.texts += [text for _, text in self.fw.drain_texts()]

    def airborne(self) -> None:
        """Armed on the ground, then climbing on the overrides: 3 s in the air."""
        self.run(0.5)
        assert self.fw.arm(self.t)
        self.run(2.6)
        self.run(3.0, CLIMB, on_ground=False)
        assert self.fw.armed and not self.fw.land_complete and self.fw.mode == "STABILIZE"
        self.texts.clear()

    def until(self, done, limit: float, **kw) -> float:
        """Run in physics steps until `done()`; the time it took (s)."""
        start = self.t
        while not done():
            assert self.t - start < limit, f"not within {limit} s"
            self.run(STEP, **kw)
        return self.t - start


def test_gcs_failsafe_after_fs_gcs_timeout_without_our_heartbeat_or_overrides() -> None:
    """FS_GCS_ENABLE 5 (LAND), FS_GCS_TIMEOUT 5 s, a receiver fitted (so no radio failsafe
    when the overrides stop): the last override is the last sight of the GCS; the 3.3 Hz
    check fires 5 s later (within one check period), clears the overrides and lands with
    the failsafe pause; our heartbeat again clears it, the mode stays LAND."""
    f = Flight({"FS_GCS_ENABLE": 5, "FS_GCS_TIMEOUT": 5}, receiver=True)
    f.airborne()
    took = f.until(lambda: f.fw.failsafe_gcs, 6.0, sticks=None, on_ground=False)
    assert 5.0 < took <= 5.0 + GCS_CHECK_PERIOD + 0.02
    assert f.texts == ["GCS Failsafe"]
    assert f.fw.mode == "LAND" and f.fw.land_pause
    assert not any(f.fw.has_override(i, f.t) for i in range(18))  # RC_Channels::clear_overrides
    f.run(0.5, sticks=None, on_ground=False, heartbeat=True)
    assert not f.fw.failsafe_gcs and f.texts[-1] == "GCS Failsafe Cleared"
    assert f.fw.mode == "LAND"


@pytest.mark.parametrize(
    ("params", "texts", "mode"),
    [
        ({"FS_GCS_ENABLE": 1}, ["GCS Failsafe", "Mode change to RTL failed: requires position"],
         "LAND"),
        (
            {"FS_GCS_ENABLE": 4},
            ["GCS Failsafe", "Mode change to SMARTRTL failed: requires position",
             "SmartRTL Unavailable, Using Land Mode"],
            "LAND",
        ),
        ({"FS_GCS_ENABLE": 5, "FS_OPTIONS": 16}, ["GCS Failsafe - Continuing Pilot Control"],
         "STABILIZE"),
    ],
)  # fmt: skip
def test_gcs_failsafe_actions(params: dict, texts: list[str], mode: str) -> None:
    f = Flight({**params, "FS_GCS_TIMEOUT": 2}, receiver=True)
    f.airborne()
    f.until(lambda: f.fw.failsafe_gcs, 3.0, sticks=None, on_ground=False)
    assert f.texts == texts and f.fw.mode == mode


def test_no_gcs_failsafe_when_off_never_seen_or_disarmed_on_the_ground() -> None:
    off = Flight({"FS_GCS_ENABLE": 0}, receiver=True)
    off.airborne()
    off.run(8.0, sticks=None, on_ground=False)
    assert not off.fw.failsafe_gcs and off.fw.mode == "STABILIZE"
    never = Flight({"FS_GCS_ENABLE": 5})
    never.run(8.0, sticks=None)
    assert not never.fw.failsafe_gcs
    idle = Flight({"FS_GCS_ENABLE": 5, "FS_GCS_TIMEOUT": 2}, receiver=True)  # disarmed: a text
    idle.run(0.5)
    idle.until(lambda: idle.fw.failsafe_gcs, 3.0, sticks=None)
    assert idle.texts == ["GCS Failsafe"] and not idle.fw.armed


def test_the_battery_reading_is_the_mean_of_its_samples_at_10_hz() -> None:
    """AP_BattMonitor_Analog::read (voltage_average) at Copter::update_batt_compass's 10 Hz:
    a 40 ms sag to 9 V inside a 100 ms reading moves it by 40/100 of the sag; between
    readings the reading (what SYS_STATUS reports) stands; a reading with no physics step
    since the last is the pack's last voltage (the ADC still sees the pack)."""
    fw = CopterFirmware(now=0.0)
    fw.update(0.0, True, 0.0)
    assert fw.battery_voltage == 0.0  # no sample yet: no reading
    for k in range(50):
        fw.battery_sample(9.0 if k < 20 else 12.4)
        fw.update(0.002 * (k + 1) - 1e-6, True, 0.0)
        assert fw.battery_voltage == 0.0
    fw.update(BATTERY_READ_PERIOD, True, 0.0)
    assert fw.battery_voltage == pytest.approx(12.4 - 3.4 * 20 / 50)
    fw.update(1.5 * BATTERY_READ_PERIOD, True, 0.0)  # between readings: it stands
    assert fw.battery_voltage == pytest.approx(12.4 - 3.4 * 20 / 50)
    fw.update(2 * BATTERY_READ_PERIOD, True, 0.0)  # no new sample: the pack's last voltage
    assert fw.battery_voltage == 12.4


def test_battery_failsafe_after_batt_low_timer_of_low_readings_dips_ride_through() -> None:
    """BATT_LOW_VOLT 10.5, BATT_LOW_TIMER 10 s, BATT_FS_LOW_ACT 1 (LAND): a 0.3 s sag to
    9.5 V every 2 s never fires (each good reading resets the timer); 10.2 V without a break
    fires more than 10 s after the first low reading: the warning, then LAND with the pause
    (set_mode_land_with_pause); SYS_STATUS's reading stays what the monitor read."""
    f = Flight({"BATT_FS_LOW_ACT": 1})
    f.airborne()
    for _ in range(10):
        f.volts = 9.5
        f.run(0.3, CLIMB, on_ground=False)
        f.volts = 12.3
        f.run(1.7, CLIMB, on_ground=False)
    assert not f.fw.failsafe_battery and f.texts == []
    f.volts = 10.2
    took = f.until(lambda: f.fw.failsafe_battery, 11.0, sticks=CLIMB, on_ground=False)
    assert 10.0 < took <= 10.0 + 2 * BATTERY_READ_PERIOD
    assert f.texts == ["Battery 1 is low 10.20V used 0 mAh", "Battery Failsafe"]
    assert f.fw.mode == "LAND" and f.fw.land_pause


def test_battery_actions_none_terminate_and_the_pre_arm_check() -> None:
    none = Flight({"BATT_LOW_TIMER": 2})
    none.airborne()
    none.volts = 10.0
    none.until(lambda: none.fw.failsafe_battery, 3.0, sticks=CLIMB, on_ground=False)
    assert none.texts == ["Battery 1 is low 10.00V used 0 mAh", "Battery Failsafe"]
    assert none.fw.mode == "STABILIZE" and none.fw.armed  # BATT_FS_LOW_ACT 0: nothing
    crit = Flight({"BATT_LOW_TIMER": 2, "BATT_CRT_VOLT": 10.0, "BATT_FS_CRT_ACT": 5})
    crit.airborne()
    crit.volts = 9.8
    crit.until(lambda: not crit.fw.armed, 3.0, sticks=CLIMB, on_ground=False)
    assert crit.texts == ["Battery 1 is critical 9.80V used 0 mAh", "Battery Failsafe",
                          "Disarming motors"]  # fmt: skip
    low = Flight()
    low.volts = 10.3
    low.run(0.5)
    assert not low.fw.arm(low.t)
    assert [text for _, text in low.fw.drain_texts()] == ["Arm: Battery 1 low voltage failsafe"]


def test_battery_failsafe_levels_fire_once_each_in_rising_order() -> None:
    """update_failsafes: the timer starts at the first low reading and any good one resets
    it; check_failsafes reports a level once, and only a higher one after it."""
    b = BatteryFailsafe(BatteryLimits(low_voltage=10.5, critical_voltage=10.0, timer=1.0))
    assert [b.update(t, 10.4) for t in (0.0, 0.5, 1.0)] == [NONE] * 3  # not yet > 1 s
    assert b.update(1.01, 10.4) == LOW and b.update(1.5, 10.4) == NONE
    assert b.update(2.0, 9.9) == NONE and b.update(3.01, 9.9) == CRITICAL
    assert b.update(5.0, 9.0) == NONE and b.level == CRITICAL
    dips = BatteryFailsafe(BatteryLimits(timer=1.0))
    for k in range(100):  # low for 0.9 s of every 1.0 s: never 1 s without a good reading
        assert dips.update(k * 0.1, 10.0 if k % 10 else 12.0) == NONE
    assert BatteryFailsafe(BatteryLimits(timer=0.0)).update(99.0, 1.0) == NONE  # 0: off
    off = BatteryFailsafe(BatteryLimits())
    assert [off.update(t, None) for t in (0.0, 20.0)] == [NONE, NONE]  # no reading
    gap = BatteryFailsafe(BatteryLimits(timer=1.0))  # no reading breaks a low run too
    assert [gap.update(t, v) for t, v in ((0.0, 10.0), (0.6, None), (0.7, 10.0))] == [NONE] * 3
    assert gap.update(1.5, 10.0) == NONE and gap.update(1.71, 10.0) == LOW
