"""The Monte-Carlo sweep (groundstation/analysis/montecarlo.py): reproducible draws within the
ranges, the same results on any number of workers or a Dask cluster; `check --monte-carlo`'s
JSON, CSV and exit code."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from groundstation.analysis.certificate.analytic import assumption2_holds
from groundstation.analysis.certificate.closed_loop import ClosedLoop, jacobian
from groundstation.analysis.montecarlo import (
    CERTIFY_SCREEN,
    draw_truth,
    format_monte_carlo,
    run_monte_carlo,
    truth_certified,
    truth_inputs,
)
from groundstation.analysis.stability import certify
from groundstation.cli import main
from groundstation.config import load_config, load_mission, with_overrides


def test_draws_stay_in_the_ranges() -> None:
    config = load_config()
    u = config.sim.uncertainty
    seqs = np.random.SeedSequence(1).spawn(50)
    for seq in seqs:
        t = draw_truth(config, u, np.random.default_rng(seq))
        assert u.bar_mass[0] <= t["bar_mass"] <= u.bar_mass[1]
        assert u.attitude_gain[0] <= t["attitude_gain"] <= u.attitude_gain[1]
        for v in t["cable_lengths"]:
            assert abs(v / 1.4 - 1) <= u.cable_length_rel
        for v in t["vehicle_masses"]:
            assert abs(v / 1.442 - 1) <= u.vehicle_mass_rel
        assert u.mocap_latency[0] <= t["mocap_latency"] <= u.mocap_latency[1]
    again = draw_truth(config, u, np.random.default_rng(seqs[3]))
    assert again == draw_truth(config, u, np.random.default_rng(seqs[3]))


def test_the_quick_certificate_answers_as_certify() -> None:
    """Each sample's certificate comes from half the evaluations (central differences alone)
    unless its slowest mode is near the bound: the answer is `certify`'s, for drawn truths
    that pass and that fail (attitude gains down to 0.3/s), and under Assumption 2 (equal
    drawn cables and vehicles, where certify's analytic conditions count too)."""
    wide = with_overrides(load_config(), ["sim.uncertainty.attitude_gain=[0.3, 3.0]"])
    equal = with_overrides(
        load_config(), ["sim.uncertainty.cable_length_rel=0", "sim.uncertainty.vehicle_mass_rel=0"]
    )
    mission = load_mission(wide.mission_path())
    answers, gaps = [], []
    for config, n in ((wide, 12), (equal, 2)):
        for seq in np.random.SeedSequence(5).spawn(n):
            truth = draw_truth(config, config.sim.uncertainty, np.random.default_rng(seq))
            inp = truth_inputs(config, mission, truth)
            full = certify(inp)
            assert truth_certified(config, mission, truth) == full.passed
            answers.append(full.passed)
            if assumption2_holds(inp):
                continue
            loop = ClosedLoop(inp)
            quick = jacobian(loop.rate, loop.equilibrium(), richardson=False)
            slowest = float(np.max(np.linalg.eigvals(quick).real))
            assert full.slowest is not None
            gaps.append(abs(slowest - full.slowest.eigenvalue.real))
    assert True in answers and False in answers
    assert assumption2_holds(inp)  # the last samples took certify's own path
    assert max(gaps) < 1e-3 * CERTIFY_SCREEN  # the screen is far wider than the difference


def test_a_mission_that_cannot_fly_fails_each_row(tmp_path: Path) -> None:
    """A flight that cannot start (a tilted n* for the PID law) fails in every sample's row;
    the workers' warm-up does not take the pool down (which would restart them for ever)."""
    bad = tmp_path / "tilted.yaml"
    bad.write_text(
        "duration: 2.0\n"
        "targets:\n"
        "  - {t: 0.0, position: [0.0, 0.0, 0.4], direction: [0.0, 0.7071, 0.7071]}\n"
    )
    config = load_config()
    r = run_monte_carlo(config, 2, workers=2, progress=False, mission=load_mission(bad))
    assert r.success_rate == 0.0
    assert all("horizontal n*" in s.error and not s.success for s in r.samples)


@pytest.mark.slow
def test_sweep_is_deterministic_across_workers() -> None:
    config = load_config()
    two = run_monte_carlo(config, 2, workers=2, progress=False, duration=15.0)
    one = run_monte_carlo(config, 2, workers=1, progress=False, duration=15.0)
    assert [s.position_error for s in two.samples] == [s.position_error for s in one.samples]
    assert [s.truth for s in two.samples] == [s.truth for s in one.samples]
    assert two.samples == one.samples  # every field but the timings
    assert all(s.setup_time > 0 and s.flight_time > 0 and s.cpu_time > 0 for s in two.samples)
    assert two.startup > 0 and one.startup > 0
    assert two.success_rate == 1.0 and two.certified_rate == 1.0
    assert max(s.position_error for s in two.samples) < 0.05
    text = format_monte_carlo(two)
    assert "2/2 succeeded (100.0 %)" in text


def _short_mission(tmp_path: Path) -> Path:
    """A 15 s hover at the paper's first target (so the sweep is quick)."""
    path = tmp_path / "short.yaml"
    path.write_text(
        "duration: 15.0\n"
        "targets:\n"
        "  - {t: 0.0, position: [0.0, 0.0, 0.4], direction: [0.0, 1.0, 0.0]}\n"
    )
    return path


def _check(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    code = main(["check", *argv])
    out, err = capsys.readouterr()
    return code, out, err


def test_check_json_csv_and_min_success(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    """--json stays one JSON document with the sweep inside; --mc-out writes the per-run
    table; no progress bar in a pipe; missing --min-success exits 1."""
    mission = _short_mission(tmp_path)
    out_csv = tmp_path / "mc.csv"
    args = ["--mission", str(mission), "--monte-carlo", "3", "--workers", "1", "--seed", "7"]
    code, out, err = _check([*args, "--json", "--mc-out", str(out_csv)], capsys)
    assert code == 0
    doc = json.loads(out)
    assert doc["passed"] is True
    mc = doc["monte_carlo"]
    assert mc["runs"] == 3 and mc["success_rate"] == 1.0 and mc["min_success"] == 0.95
    assert "monte carlo" not in err  # stderr is not a terminal: no bar
    with out_csv.open() as f:
        rows = list(csv.DictReader(f))
    assert [int(r["index"]) for r in rows] == [0, 1, 2]
    for row, sample in zip(rows, mc["samples"], strict=True):
        assert float(row["position_error_m"]) == sample["position_error_m"]
        assert float(row["bar_mass_kg"]) == sample["bar_mass_kg"]
        assert 0.0 < sample["position_error_m"] < 0.05 and row["success"] == "1"
    # a tolerance no flight meets: the sweep fails and so does the command
    tight = ["--set", "sim.uncertainty.position_tolerance=0.0001"]
    code, out, _ = _check([*args, *tight], capsys)
    assert code == 1
    assert "0/3 succeeded" in out and "FAILED" in out
    code, out, _ = _check([*args, *tight, "--min-success", "0"], capsys)
    assert code == 0
    assert _check([*args, "--min-success", "1.5"], capsys)[0] == 2


@pytest.mark.slow
def test_sweep_on_a_dask_local_cluster(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    """`--scheduler ADDRESS` runs the sweep on a Dask cluster (here a `distributed`
    LocalCluster of 2 worker processes) with the same per-run results as one local process."""
    from distributed import LocalCluster

    mission = _short_mission(tmp_path)
    args = ["--mission", str(mission), "--monte-carlo", "4", "--seed", "3", "--json"]
    with LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
    ) as cluster:
        code, out, _ = _check([*args, "--scheduler", cluster.scheduler_address], capsys)
    assert code == 0
    on_dask = json.loads(out)["monte_carlo"]
    assert on_dask["workers"] == 2
    code, out, _ = _check([*args, "--workers", "1"], capsys)
    local = json.loads(out)["monte_carlo"]
    assert on_dask["samples"] == local["samples"]
    assert local["success_rate"] == 1.0
