"""Hostile configs: a seeded fuzzer of 300+ mutations of the paper's setup.

Every mutation either is rejected by the loader, the cross-checks or `check` with one line
naming a key, or is accepted and then runs `check` and half a second of `sim` without a traceback:
whatever `sim` or `fly` would fail on, `check` rejects first.
"""

from __future__ import annotations

import copy
import random
import re
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from groundstation.cli import main
from groundstation.config import (
    ConfigError,
    apply_overrides,
    check_mission_fits,
    config_from_plain,
    load_config,
    load_mission,
    to_plain,
)

# "key.path: reason" or "<file>: reason", one line
_ONE_LINE_KEY = re.compile(r"^(config error: )?[\w./\-]+(\.\d+)*: \S.*$")

_HOSTILE: tuple[Any, ...] = (
    0,
    -1,
    1e300,
    -1e300,
    1e-300,
    1.7e308,
    2**70,
    1e12,
    1e-9,
    "abc",
    "",
    [],
    [1.0, 2.0, 3.0, 4.0],
    {},
    None,
    True,
    float("nan"),
    float("inf"),
)


_SCALES = (0.0, -1.0, 1e-6, 1e-3, 0.5, 0.9, 1.1, 2.0, 10.0, 1e6, 1e300)


def _leaves(tree: Any, prefix: str = "") -> list[tuple[str, Any]]:
    if isinstance(tree, dict):
        return [leaf for k, v in tree.items() for leaf in _leaves(v, f"{prefix}{k}.")]
    if isinstance(tree, list) and tree and not all(isinstance(v, int | float) for v in tree):
        return [leaf for i, v in enumerate(tree) for leaf in _leaves(v, f"{prefix}{i}.")]
    return [(prefix[:-1], tree)]


def _yaml(value: Any) -> str:
    if isinstance(value, float):
        if value != value:
            return ".nan"
        if value in (float("inf"), float("-inf")):
            return ".inf" if value > 0 else "-.inf"
        return repr(value)
    if value is None:
        return "null"
    if value is True:
        return "true"
    if isinstance(value, str):
        return value or "''"
    return repr(value).replace("'", '"')


def mutations(seed: int, count: int) -> list[list[str]]:
    """`count` override lists: one or two leaves set to hostile or scaled values."""
    rng = random.Random(seed)
    leaves = [(k, v) for k, v in _leaves(to_plain(load_config())) if k != "source_path"]
    out = []
    for _ in range(count):
        sets = []
        for _ in range(rng.choice((1, 1, 1, 2))):
            key, value = rng.choice(leaves)
            kind = rng.random()
            if kind < 0.5:
                new: Any = rng.choice(_HOSTILE)
            elif isinstance(value, bool) or not isinstance(value, int | float | list):
                new = rng.choice(_HOSTILE)
            elif isinstance(value, list):
                scale = rng.choice((0.0, -1.0, 1e-6, 0.5, 1.2, 2.0, 1e6, 1e300))
                new = [v * scale for v in value]
            else:
                new = value * rng.choice(_SCALES)
                new = int(new) if isinstance(value, int) and abs(new) < 2**63 else new
            sets.append(f"{key}={_yaml(new)}")
        out.append(sets)
    return out


def _assert_one_line(message: str) -> None:
    assert "\n" not in message.strip() and "Traceback" not in message, message
    assert _ONE_LINE_KEY.match(message.strip()), message


def _assert_names_no_parent(message: str, sets: list[str]) -> None:
    """A rejection names the mutated key itself, or another key (a cross-check), never the
    section that holds the mutated key."""
    named = message.removeprefix("config error: ").split(":")[0]
    for s in sets:
        key = s.partition("=")[0]
        assert not key.startswith(named + "."), (s, message)


def test_config_fuzzer(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """330 seeded mutations, in process: rejected in one line naming a key, or run clean."""
    rejected = accepted = 0
    log = tmp_path / "sim.mcap"
    for sets in mutations(seed=12, count=330):
        try:
            config = load_config(None, sets)
            check_mission_fits(config, load_mission(config.mission_path()))
        except ConfigError as exc:
            _assert_one_line(str(exc))
            _assert_names_no_parent(str(exc), sets)
            rejected += 1
            continue
        accepted += 1
        argv = [a for s in sets for a in ("--set", s)]
        capsys.readouterr()
        code = main(["check", *argv])
        out = capsys.readouterr()
        assert code in (0, 1), (sets, out.err)
        if code == 0:
            code = main(["sim", *argv, "--duration", "0.5", "--log", str(log)])
            out = capsys.readouterr()
            assert code == 0, (sets, out.err)
        else:
            # check's refusal is what sim and fly print before refusing
            assert main(["sim", *argv, "--duration", "0.5", "--log", str(log)]) == 1
            err = capsys.readouterr().err.strip()
            assert err.startswith("refused:") and "\n" not in err, err
    assert rejected >= 150 and accepted >= 40, (rejected, accepted)


@pytest.mark.parametrize(
    "override, key",
    [
        ("sim.bar_mass=0", "sim.bar_mass"),
        ("recorder.flush_period=1e308", "recorder.flush_period"),
        ("controller.saturation.i_z=1e300", "controller.saturation.i_z"),
        ("system.bar_length=1e300", "system.bar_length"),
        ("controller.integral_init_bar_mass=1.7e308", "controller.integral_init_bar_mass"),
        ("vehicles.0.thrust_max=1e-9", "vehicles.0.thrust_max"),
        ("system.vehicle_masses.0=1e12", "system.vehicle_masses"),
        ("system.vehicle_masses.0=30", "vehicles.0.thrust_max"),
        ("vehicles.1.thrust_max=1e300", "vehicles.1.thrust_max"),
        ("supervisor.geofence_min=[0, 0, 5]", "supervisor.geofence_max"),
        ("supervisor.geofence_max=[3, 3, 0.3]", "mission.targets.0.position"),
        ("sim.battery.voltage_empty=12.6", "sim.battery.voltage_empty"),
        ("sim.mocap.position_noise=1e12", "sim.mocap.position_noise"),
        ("supervisor.min_battery_voltage=13", "supervisor.min_battery_voltage"),
        ("mocap.rate=5", "supervisor.stale_hold"),
        ("sim.seed=18446744073709551616", "sim.seed"),
    ],
)
def test_the_issues_configs_are_rejected(override: str, key: str) -> None:
    """The configs that once crashed `sim` or passed `check` absurdly."""
    with pytest.raises(ConfigError) as info:
        config = load_config(None, [override])
        check_mission_fits(config, load_mission(config.mission_path()))
    _assert_one_line(str(info.value))
    assert str(info.value).startswith(f"{key}"), str(info.value)


def test_cli_rejects_hostile_configs_in_one_line(tmp_path: Path) -> None:
    """A handful through the CLI: a binary file, bad YAML, an absurd value: exit 2, one line."""
    binary = tmp_path / "binary.yaml"
    binary.write_bytes(bytes(range(256)) * 4)
    bad_yaml = tmp_path / "bad.yaml"
    bad_yaml.write_text("system: {vehicle_masses: [1, 2\n")
    cases = [
        ["check", "--config", str(binary)],
        ["check", "--config", str(bad_yaml)],
        ["check", "--set", "sim.bar_mass=0"],
        ["sim", "--set", "vehicles.0.thrust_max=1e-9", "--duration", "1"],
        ["check", "--set", "supervisor.geofence_min=[0, 0, 5]"],
    ]
    for argv in cases:
        r = subprocess.run(
            [sys.executable, "-m", "groundstation", *argv],
            capture_output=True,
            text=True,
            timeout=60,
            cwd=tmp_path,
        )
        assert r.returncode == 2, (argv, r.stderr)
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("config error: "), (argv, r.stderr)
        _assert_one_line(lines[0])


#: One value of each type YAML can give a leaf (and the numbers at the ends of the range).
_KINDS: tuple[Any, ...] = (
    "abc",
    [],
    {},
    None,
    True,
    float("nan"),
    1e300,
    -1e300,
    2**70,
    -1,
    0,
    1,
    1e-300,
)


def test_every_leaf_takes_a_value_of_every_type() -> None:
    """Every leaf of the paper's config (the vehicles' firmware parameters included) set to
    a value of each type: accepted, or rejected in one line naming that leaf itself (never
    the section holding it) and quoting the value as written, or naming another key (a
    cross-check). Nothing raises but ConfigError."""
    plain = to_plain(load_config())
    leaves = [k for k, _ in _leaves(plain) if k != "source_path"]
    assert "sim.vehicles.1.params.RC1_TRIM" in leaves and len(leaves) > 200
    rejected = 0
    for key in leaves:
        for value in _KINDS:
            sets = [f"{key}={_yaml(value)}"]
            try:
                config_from_plain(apply_overrides(copy.deepcopy(plain), sets))
            except ConfigError as exc:
                message = str(exc)
                _assert_one_line(message)
                _assert_names_no_parent(message, sets)
                rejected += 1
                if message.split(":")[0] == key and not isinstance(value, list | dict):
                    forms = {repr(value), str(value)}
                    if isinstance(value, int | float) and not isinstance(value, bool):
                        forms.add(repr(float(value)))
                    assert any(f in message for f in forms), (sets, message)
    assert rejected > 0.5 * len(leaves) * len(_KINDS), rejected


@pytest.mark.parametrize(
    "override, message",
    [
        (
            "sim.vehicles.0.params.PILOT_Y_RATE=1.0e+300",
            "sim.vehicles.0.params.PILOT_Y_RATE: must fit its type REAL32 "
            "(-3.40282e+38..3.40282e+38), got 1e+300",
        ),
        (
            "sim.vehicles.0.params.PILOT_Y_RATE=1e300",
            "sim.vehicles.0.params.PILOT_Y_RATE: expected a number, got the text '1e300' (YAML "
            "reads an exponent as a number only with a point and a sign: 1.0e+3)",
        ),
        (
            "sim.vehicles.1.params.RC1_TRIM=-1500",
            "sim.vehicles.1.params.RC1_TRIM: need RC1_MIN < RC1_TRIM < RC1_MAX, "
            "got 1100 < -1500 < 1900",
        ),
        (
            "sim.vehicles.1.params.RC1_TRIM=1000000",
            "sim.vehicles.1.params.RC1_TRIM: must fit its type INT16 (-32768..32767), got 1000000",
        ),
        (
            "sim.vehicles.1.params.RC1_TRIM=2500",
            "sim.vehicles.1.params.RC1_TRIM: need RC1_MIN < RC1_TRIM < RC1_MAX, "
            "got 1100 < 2500 < 1900",
        ),
        ("vehicles.1.name=uav3", "vehicles.1.name: must be uav2, got 'uav3'"),
    ],
)
def test_the_findings_name_the_exact_key_and_the_value_as_written(
    override: str, message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    """What `sim` says of the configs that raised or named the section: exit 2, one line."""
    assert main(["sim", "--set", override, "--duration", "0.1"]) == 2
    assert capsys.readouterr().err.strip() == f"config error: {message}"
