"""The bar-yaw damping k_psi (beyond P&D): its certificate, analytic against numerical, the
refusal past the unstable end, and `check --suggest k_psi` (docs/stability.md)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from groundstation.analysis.certificate.analytic import (
    analytic_blocks,
    analytic_eigenvalues,
    yaw_damping_interval,
)
from groundstation.analysis.certificate.closed_loop import ClosedLoop, numerical_modes
from groundstation.analysis.certificate.inputs import CertInputs
from groundstation.analysis.certificate.routh import companion, is_hurwitz
from groundstation.analysis.certificate.yaw_damping import suggest_k_psi
from groundstation.analysis.check import refusal_for_config, run_check
from groundstation.analysis.stability import certify
from groundstation.cli import main
from groundstation.config import ConfigError, load_config

PAPER = CertInputs()


@pytest.fixture(scope="module")
def suggestion():
    return suggest_k_psi(PAPER)


@pytest.mark.parametrize("k_psi", [0.3, 0.8, 1.5, 2.0])
@pytest.mark.parametrize("attitude_loop", [True, False])
def test_analytic_psi_block_is_the_numerical_spectrum(k_psi: float, attitude_loop: bool) -> None:
    """The term moves only A_psi's s coefficient: a1 = p3 p1 (k_dy - k_psi) with the attitude
    loop, p1 (k_dy - k_psi) without; every other block is the paper's."""
    inp = replace(PAPER, k_psi=k_psi)
    modes, _, _ = numerical_modes(ClosedLoop(inp, attitude_loop=attitude_loop))
    ana = analytic_eigenvalues(inp, attitude_loop)
    paper = analytic_blocks(PAPER, attitude_loop)
    for motion, lams in ana.items():
        num = np.sort_complex(np.array([m.eigenvalue for m in modes if m.motion == motion]))
        assert num == pytest.approx(np.sort_complex(lams), rel=1e-6, abs=1e-8), motion
        if motion != "psi":
            assert analytic_blocks(inp, attitude_loop)[motion] == paper[motion]


def test_routh_interval_against_the_numerical_unstable_end(suggestion) -> None:
    lo, hi = yaw_damping_interval(PAPER)
    assert (lo, hi) == pytest.approx((-0.0842, 1.6634), abs=1e-4)
    # it is exactly where Routh's table of the block changes sign ...
    for k, ok in ((lo - 1e-6, False), (lo + 1e-6, True), (hi - 1e-6, True), (hi + 1e-6, False)):
        assert is_hurwitz(analytic_blocks(replace(PAPER, k_psi=k))["psi"]) is ok
    # ... and where the independent numerical linearisation loses its coupled mode
    assert suggestion.unstable_end == pytest.approx(hi, rel=2e-4)
    coupled = max(
        np.linalg.eigvals(companion(analytic_blocks(replace(PAPER, k_psi=hi))["psi"])).real
    )
    assert abs(coupled) < 1e-6
    crossing = max(
        (m for m in numerical_modes(ClosedLoop(replace(PAPER, k_psi=hi)))[0] if m.motion == "psi"),
        key=lambda m: m.eigenvalue.real,
    )
    assert abs(crossing.eigenvalue.imag) == pytest.approx(1.67, abs=0.01)  # rad/s


def test_suggested_gain_is_4_times_faster_and_passes(suggestion) -> None:
    assert suggestion.k_psi == 0.8
    assert suggestion.plateau == pytest.approx((0.342, 1.259), abs=2e-3)
    assert suggestion.paper.motion == "psi"
    assert suggestion.paper.eigenvalue.real == pytest.approx(-0.04196, abs=1e-5)
    assert suggestion.slowest.eigenvalue.real == pytest.approx(-0.2055, abs=1e-4)
    assert suggestion.speedup >= 4.0  # 4.90
    assert suggestion.yaw.eigenvalue.real == pytest.approx(-0.3881, abs=1e-4)
    assert suggestion.margin == pytest.approx(2.08, abs=0.01)
    config = load_config(None, ["controller.gains.k_psi=0.8"])
    text, code = run_check(config)
    assert code == 0 and refusal_for_config(config) is None
    row = next(line for line in text.splitlines() if line.startswith("yaw damping"))
    assert row.split()[-4:] == ["0.8", "1.663", "2.08x", "PASS"]
    assert "slowest mode: z, lambda = -0.2055 ± 0.7625j 1/s" in text
    paper = certify(PAPER).slowest.eigenvalue.real
    assert certify(replace(PAPER, k_psi=0.8)).slowest.eigenvalue.real <= 4.0 * paper


def test_past_the_unstable_end_is_refused_naming_the_numerical_check() -> None:
    config = load_config(None, ["controller.gains.k_psi=2.0"])
    text, code = run_check(config)
    assert code == 1
    refusal = refusal_for_config(config)
    assert "numerical: linearised closed loop Hurwitz" in refusal and "0.1429 < 0" in refusal
    assert "yaw damping (beyond P&D)" in refusal and "2 < 1.663" in refusal
    assert "slowest mode: psi, lambda = 0.1429 ± 1.597j 1/s" in text
    # outside Assumption 2 only the numerical check speaks, and it still refuses
    other = load_config(None, ["controller.gains.k_psi=2.0", "system.vehicle_masses=[1.442, 1.5]"])
    refusal = refusal_for_config(other)
    assert refusal.startswith("gains not certified: numerical: linearised closed loop Hurwitz")
    assert main(["sim", "--set", "controller.gains.k_psi=2.0", "--duration", "1"]) == 1


def test_default_certificate_is_the_papers() -> None:
    text, code = run_check(load_config())
    assert code == 0 and "yaw damping" not in text
    assert "slowest mode: psi, lambda = -0.04196 ± 4.699j 1/s" in text


def test_negative_gain_is_a_config_error() -> None:
    with pytest.raises(ConfigError, match=r"controller\.gains\.k_psi: must be >= 0"):
        load_config(None, ["controller.gains.k_psi=-0.1"])
    # the certificate itself knows the lower end too
    lo, _ = yaw_damping_interval(PAPER)
    fails = certify(replace(PAPER, k_psi=1.1 * lo)).failed
    assert [c.kind for c in fails if c.name.startswith("yaw damping")] == ["lower"]


def test_cli_suggest(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["check", "--suggest", "k_psi"]) == 0
    out = capsys.readouterr().out
    assert "k_psi = 0.8 1/s: slowest mode z, lambda = -0.2055 ± 0.7625j 1/s" in out
    assert "4.90x faster" in out
    assert "unstable end: k_psi = 1.663 1/s (Routh bound of A_psi: 1.663); margin 2.08x" in out
    assert "use: --set controller.gains.k_psi=0.8" in out
