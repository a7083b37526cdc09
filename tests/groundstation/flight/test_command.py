"""A command `fly` refuses says why on one line and nothing else: no summary of a flight that
never flew, no simulator started for it, exit 1."""

from __future__ import annotations

import pytest

from groundstation.cli import main
from sitl.paths import configs_dir

TOGNON = str(configs_dir() / "tognon_table1.yaml")
TILTED = str(configs_dir() / "missions" / "tognon_table1.yaml")  # n* pitched by pi/8
UNSTABLE = ["--config", TOGNON, "--set", "controller.admittance.internal_force=-1"]


@pytest.mark.parametrize(
    ("argv", "reason"),
    [
        (["sim", "--wire", "--yes", "--mission", TILTED], "refused: targets.0.direction: the PID"),
        (
            ["fly", "--yes", "--mission", TILTED, "--set", "mocap.source=udp"],
            "refused: targets.0.direction: the PID",
        ),
        (["sim", "--wire", "--yes", *UNSTABLE], "refused: desired load pose not stable"),
    ],
)
def test_a_refused_flight_prints_only_its_reason(argv, reason, capsys) -> None:
    code = main(argv)
    out, err = capsys.readouterr()
    assert code == 1
    assert out == ""  # no "sitl: ..." line, no "0 ticks", no "log: None"
    assert err.count("\n") == 1 and err.startswith(reason)


@pytest.mark.parametrize(
    ("extra", "reason"),
    [
        (["--forward", "uav3=udpout:127.0.0.1:14550"], "no vehicle 'uav3' in the config"),
        (["--forward", "uav1=tcp:127.0.0.1:5760"], "only udpout and udpin are forwarded"),
        (["--forward", "uav1=udpout:127.0.0.1:14550", "--forward-allow", "ARM"], "no MAVLink"),
    ],
)
def test_a_bad_forward_is_refused_on_one_line(extra, reason, capsys) -> None:
    code = main(["sim", "--wire", "--yes", *extra])
    out, err = capsys.readouterr()
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and err.startswith("sim: --forward") and reason in err


def test_forward_without_wire_is_refused(capsys) -> None:
    assert main(["sim", "--forward", "uav1=udpout:127.0.0.1:14550"]) == 2
    out, err = capsys.readouterr()
    assert out == "" and err == "sim: --forward needs --wire (the fast simulation has no MAVLink)\n"
