"""`groundstation check` (groundstation/analysis/check.py): the table, exit codes, JSON, refusal."""

from __future__ import annotations

import json

import pytest

from groundstation.analysis.certificate.inputs import inputs_from_config
from groundstation.analysis.check import refusal_for_config, refusal_message, run_check
from groundstation.analysis.stability import certify
from groundstation.config import load_config

KT_BOUND = 2.9 / 2.4


def test_paper_config_passes_with_margins() -> None:
    text, code = run_check(load_config())
    assert code == 0
    for name, value, bound, margin in (
        ("(41) attitude inner loop", "6", "1.208", "4.97x"),
        ("Theorem 5 integral gain", "0.5", "1.164", "2.33x"),
        ("Theorem 5 integral authority", "4.75", "1.123", "4.23x"),
    ):
        row = next(line for line in text.splitlines() if line.startswith(name))
        assert row.split()[-4:] == [value, bound, margin, "PASS"]
    assert "slowest mode: psi, lambda = -0.04196 ± 4.699j 1/s" in text
    assert "steady integral xi* = 2.3038, 2.3038 m s" in text
    assert text.rstrip().endswith("certificate: PASS")
    assert refusal_for_config(load_config()) is None


@pytest.mark.parametrize(("kt", "code"), [(KT_BOUND - 0.005, 1), (KT_BOUND + 0.005, 0)])
def test_attitude_gain_around_41(kt: float, code: int) -> None:
    config = load_config(None, [f"system.attitude_gain={kt}"])
    text, rc = run_check(config)
    assert rc == code
    row = next(line for line in text.splitlines() if line.startswith("(41)"))
    assert row.endswith("FAIL" if code else "PASS")
    refusal = refusal_for_config(config)
    if code:
        assert "(41) attitude inner loop" in refusal and "1.208" in refusal
    else:
        assert refusal is None


def test_integral_gain_past_theorem5_is_refused() -> None:
    config = load_config(None, ["controller.gains.ki_z=1.2"])
    _text, rc = run_check(config)
    assert rc == 1
    refusal = refusal_for_config(config)
    assert "Theorem 5 integral gain" in refusal and "1.164" in refusal
    # the law told the true mass is judged by (46) instead: 1.2 is exactly its bound
    known = load_config(None, ["controller.gains.ki_z=1.19", "controller.bar_mass=0.33"])
    assert run_check(known)[1] == 0
    known = load_config(None, ["controller.gains.ki_z=1.21", "controller.bar_mass=0.33"])
    assert "(46) integral gain" in refusal_for_config(known)


def test_json_output() -> None:
    text, rc = run_check(load_config(), json=True)
    data = json.loads(text)
    assert rc == 0 and data["passed"] and data["analytic"]
    assert len(data["modes"]) == 24
    assert data["slowest"]["motion"] == "psi"
    assert data["slowest"]["eigenvalue"][0] == pytest.approx(-0.04196, abs=5e-5)
    names = [c["name"].split(":")[0] for c in data["conditions"]]
    assert "(41) attitude inner loop" in names and "numerical" in names
    assert data["inputs"]["law_bar_mass"] == 0.0


def test_outside_assumption_2_uses_the_spectrum() -> None:
    config = load_config(None, ["system.vehicle_masses=[1.442, 1.6]"])
    text, rc = run_check(config)
    assert rc == 0
    assert "Assumption 2 does not hold" in text
    assert "(41)" not in text


def test_refusal_message_names_every_failure() -> None:
    config = load_config(None, ["system.attitude_gain=0.6", "controller.gains.ki_z=1.5"])
    cert = certify(inputs_from_config(config))
    msg = refusal_message(cert)
    assert "(41)" in msg and "Theorem 5 integral gain" in msg and "numerical" in msg
