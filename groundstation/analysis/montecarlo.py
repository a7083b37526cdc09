"""`groundstation check --monte-carlo N`: N closed-loop simulations of the mission with the
truth drawn around the config, spread over every CPU core, or over a Dask cluster with
`--scheduler ADDRESS` (docs/stability.md).

Each sample i draws, uniformly within `sim.uncertainty` (UncertaintyConfig), the true bar
mass, each cable length and vehicle mass (relative half-widths), the attitude gain k_theta
of (36), the battery's thrust loss per minute, the mocap position noise (angle noise scaled
alike) and latency; the law keeps its configured model and gains. The draws come from
`numpy.random.SeedSequence(sim.seed).spawn(N)[i]`, and the sample's simulation seed from
the same sequence, so a sweep is reproducible and independent of the number of workers.
Each worker process (local or Dask) imports the simulation and loads its compiled kernels
once, when it starts (`_warm_worker`), so a sample's times are its own: `setup_time` (the
draw, the certificate and the assembly) and `flight_time` (the loop).

A sample succeeds when every mission phase ends (1 s before the next event, as
`groundstation.summary.PhaseStats` samples it) with the bar within position_tolerance of p*, and
every set-point phase (one that ends at a target change or the mission's end without a
disturbance inside it) also within attitude_tolerance of n*. A phase that starts with an
impulse is judged on position only: the bar-yaw mode is lightly damped (errata,
"properties": time constant over 20 s), so an impulse's yaw swing outlasts the phase.
The linear certificate of the drawn truth (same law) is reported
next to it.
"""

from __future__ import annotations

import csv
import json
import math
import multiprocessing
import os
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from groundstation.analysis.certificate.analytic import assumption2_holds
from groundstation.analysis.certificate.closed_loop import ClosedLoop, jacobian
from groundstation.analysis.certificate.inputs import CertInputs, inputs_from_config
from groundstation.analysis.stability import HURWITZ_BOUND, certify
from groundstation.config import Config, ConfigError, Mission, load_mission
from sitl.config import UncertaintyConfig

__all__ = [
    "McResult",
    "McSample",
    "check_monte_carlo",
    "draw_truth",
    "format_monte_carlo",
    "monte_carlo_json",
    "run_monte_carlo",
    "run_sample",
    "truth_certified",
    "truth_inputs",
    "write_samples_csv",
]


@dataclass(frozen=True)
class McSample:
    """One simulation. truth: the drawn values (bar_mass kg, cable_lengths m,
    vehicle_masses kg, attitude_gain 1/s, thrust_loss_per_minute, mocap_noise m,
    mocap_latency s).  position_error m / attitude_error rad: the worst over the phase ends;
    max_cable_angle rad over the flight.  certified: the linear certificate of this truth
    passes.  error: why the simulation did not finish ("" if it did: an exception, or the
    supervisor's failsafe that ended it).  setup_time /
    flight_time: wall s in the worker for the draw, certificate and assembly / the loop;
    cpu_time: the worker's CPU s for the whole sample, which a busy machine inflates less
    (the times are not part of the result: equality and the per-run table ignore them)."""

    index: int
    truth: dict
    success: bool
    position_error: float
    attitude_error: float
    max_cable_angle: float
    certified: bool
    error: str = ""
    setup_time: float = field(default=0.0, compare=False)
    flight_time: float = field(default=0.0, compare=False)
    cpu_time: float = field(default=0.0, compare=False)


@dataclass(frozen=True)
class McResult:
    """samples in index order; success_rate in [0, 1]; wall_time s; workers used; startup:
    s until the workers could fly (spawning, imports, loading the compiled kernels), taken
    as the first sample's arrival less its own setup and flight time."""

    samples: tuple[McSample, ...]
    success_rate: float
    certified_rate: float
    wall_time: float
    workers: int
    position_tolerance: float
    attitude_tolerance: float
    startup: float = 0.0

    def mean_times(self) -> tuple[float, float, float]:
        """The mean s per sample in its worker: (setup, flight, CPU)."""
        n = max(len(self.samples), 1)
        return (
            sum(s.setup_time for s in self.samples) / n,
            sum(s.flight_time for s in self.samples) / n,
            sum(s.cpu_time for s in self.samples) / n,
        )

    def worst(self, key: str) -> McSample:
        """The sample with the largest `key` ("position_error", "attitude_error",
        "max_cable_angle"); NaN (failed run) counts as the worst."""
        return max(
            self.samples,
            key=lambda s: math.inf if math.isnan(getattr(s, key)) else getattr(s, key),
        )


def draw_truth(config: Config, ranges: UncertaintyConfig, rng: np.random.Generator) -> dict:
    """One truth drawn uniformly within `ranges` around the config."""
    s, sim = config.system, config.sim

    def rel(values: tuple[float, float], half: float) -> tuple[float, float]:
        return tuple(float(v * (1.0 + rng.uniform(-half, half))) for v in values)  # type: ignore[return-value]

    return {
        "bar_mass": float(rng.uniform(*ranges.bar_mass)),
        "cable_lengths": rel(sim.cable_lengths or s.cable_lengths, ranges.cable_length_rel),
        "vehicle_masses": rel(sim.vehicle_masses or s.vehicle_masses, ranges.vehicle_mass_rel),
        "attitude_gain": float(rng.uniform(*ranges.attitude_gain)),
        "thrust_loss_per_minute": float(rng.uniform(*ranges.thrust_loss_per_minute)),
        "mocap_noise": float(rng.uniform(*ranges.mocap_noise)),
        "mocap_latency": float(rng.uniform(*ranges.mocap_latency)),
    }


def truth_config(config: Config, truth: dict, seed: int) -> Config:
    """The config with its `sim` section set to the drawn truth."""
    sim = config.sim
    nominal = sim.mocap.position_noise
    angle = sim.mocap.angle_noise * (truth["mocap_noise"] / nominal) if nominal > 0 else 0.0
    new_sim = replace(
        sim,
        seed=seed,
        bar_mass=truth["bar_mass"],
        cable_lengths=truth["cable_lengths"],
        vehicle_masses=truth["vehicle_masses"],
        attitude_gain=truth["attitude_gain"],
        battery=replace(sim.battery, thrust_loss_per_minute=truth["thrust_loss_per_minute"]),
        mocap=replace(
            sim.mocap,
            position_noise=truth["mocap_noise"],
            angle_noise=angle,
            latency=truth["mocap_latency"],
        ),
    )
    return replace(config, sim=new_sim)


CERTIFY_SCREEN = 1e-4
"""1/s: `truth_certified` answers from the quick spectrum (central differences alone, half
the certificate's evaluations) only when its slowest real part is this far from
`HURWITZ_BOUND`; the two spectra differ by about 1e-7 1/s on the drawn truths (a test
compares them), so the answer is the full certificate's."""


def truth_inputs(config: Config, mission: Mission, truth: dict) -> CertInputs:
    """The certificate's inputs for the drawn plant (the law as configured)."""
    inp = inputs_from_config(config, mission)
    bar_length = config.system.bar_length
    return replace(
        inp,
        true_bar_mass=truth["bar_mass"],
        bar_inertia=max(truth["bar_mass"], 1e-6) * bar_length**2 / 12.0,
        attitude_gain=truth["attitude_gain"],
        vehicle_masses=truth["vehicle_masses"],
        cable_lengths=truth["cable_lengths"],
    )


def truth_certified(config: Config, mission: Mission, truth: dict) -> bool:
    """Whether the linear certificate (`certify`) of the drawn plant passes. Outside
    Assumption 2 (unequal drawn masses or cables) that is the numerical condition alone,
    decided here from the quick spectrum unless it lies within `CERTIFY_SCREEN` of the bound;
    otherwise, and whenever the quick spectrum is not finite, from `certify` itself."""
    inp = truth_inputs(config, mission, truth)
    if not assumption2_holds(inp):
        try:
            loop = ClosedLoop(inp)
            a = jacobian(loop.rate, loop.equilibrium(), richardson=False)
            slowest = float(np.max(np.linalg.eigvals(a).real))
        except ValueError:  # no equilibrium, or a spectrum that did not converge
            slowest = math.nan
        if math.isfinite(slowest) and abs(slowest - HURWITZ_BOUND) > CERTIFY_SCREEN:
            return slowest < HURWITZ_BOUND
    try:
        return certify(inp).passed
    except ValueError:
        return False


def run_sample(
    args: tuple[Config, Mission, UncertaintyConfig, int, np.random.SeedSequence, float | None],
) -> McSample:
    """Draw sample `index`'s truth from its seed sequence and fly the mission."""
    from groundstation.sim.rigid import run_simulation

    started, cpu = time.perf_counter(), time.process_time()
    config, mission, ranges, index, seq, duration = args
    rng = np.random.default_rng(seq)
    truth = draw_truth(config, ranges, rng)
    seed = int(seq.generate_state(1)[0])
    cfg = truth_config(config, truth, seed)
    certified = truth_certified(config, mission, truth)
    try:
        result = run_simulation(cfg, mission, log_path=None, duration=duration)
    except Exception as exc:
        setup, cpu = time.perf_counter() - started, time.process_time() - cpu
        return McSample(
            index, truth, False, math.nan, math.nan, math.nan, certified, repr(exc), setup, 0.0, cpu
        )
    setup = time.perf_counter() - started - result.wall_time
    cpu = time.process_time() - cpu
    pos = max((ph.position_error for ph in result.phases), default=math.nan)
    att = max((ph.attitude_error for ph in result.phases), default=math.nan)
    cable = max((ph.max_cable_angle for ph in result.phases), default=math.nan)
    kicked = {d.t for d in mission.disturbances}
    stopped = result.failsafe.describe() if result.failsafe is not None else ""
    ok = bool(
        not stopped
        and result.phases
        and all(
            ph.position_error < ranges.position_tolerance
            and (ph.start in kicked or ph.attitude_error < ranges.attitude_tolerance)
            for ph in result.phases
        )
    )
    return McSample(
        index, truth, ok, pos, att, cable, certified, stopped, setup, result.wall_time, cpu
    )


def _progress_bar(n: int, enabled: bool | None):
    """A tqdm bar on stderr, shown only when stderr is a terminal (never in a pipe or a log);
    plain ASCII without colour when NO_COLOR is set (https://no-color.org)."""
    from tqdm import tqdm  # type: ignore[import-untyped]

    if enabled is None:
        enabled = sys.stderr.isatty()
    return tqdm(
        total=n,
        desc="monte carlo",
        unit="run",
        file=sys.stderr,
        disable=not enabled,
        ascii=True if os.environ.get("NO_COLOR") else None,
        dynamic_ncols=True,
    )


def _warm_worker(config: Config, mission: Mission) -> None:
    """A worker's start: import the simulation and fly 0.05 s, so numba's cached kernels are
    loaded before the first sample. Never raises (a pool would restart a worker whose
    initializer failed, for ever): a flight that cannot start fails in each sample's row."""
    try:
        from groundstation.sim.rigid import run_simulation

        run_simulation(config, mission, duration=0.05)
    except Exception:
        return


def _local_samples(jobs: Sequence[tuple], workers: int) -> Iterator[McSample]:
    """The samples in completion order from `workers` spawned processes (1: this process).
    One job per task: a run takes far longer than its dispatch (about 0.2 ms for the pickled
    job and sample), and single jobs keep the workers' ends level."""
    config, mission = jobs[0][0], jobs[0][1]
    if workers == 1:
        _warm_worker(config, mission)
        for job in jobs:
            yield run_sample(job)
        return
    ctx = multiprocessing.get_context("spawn")
    with ctx.Pool(workers, initializer=_warm_worker, initargs=(config, mission)) as pool:
        yield from pool.imap_unordered(run_sample, jobs, chunksize=1)


def _dask_samples(jobs: Sequence[tuple], scheduler: str) -> tuple[Iterator[McSample], int]:
    """The samples in completion order from the Dask cluster at `scheduler` (its workers need
    this package importable; each is warmed once, `_warm_worker`), and the cluster's thread
    count."""
    from distributed import Client, as_completed

    client = Client(scheduler)
    threads = sum(w.get("nthreads", 1) for w in client.scheduler_info()["workers"].values())

    def gen() -> Iterator[McSample]:
        try:
            client.run(_warm_worker, jobs[0][0], jobs[0][1])  # once on every worker
            futures = client.map(run_sample, jobs, pure=False)
            for fut in as_completed(futures):
                yield fut.result()
        finally:
            client.close()

    return gen(), max(threads, 1)


def run_monte_carlo(
    config: Config,
    n: int,
    ranges: UncertaintyConfig | None = None,
    workers: int | None = os.cpu_count(),
    progress: bool | None = None,
    mission: Mission | None = None,
    duration: float | None = None,
    on_sample: Callable[[McSample], None] | None = None,
    scheduler: str | None = None,
) -> McResult:
    """N simulations of the mission (default: the config's) with drawn truths, over
    `workers` local processes (1: in this process) or, with `scheduler` (a Dask scheduler's
    address, e.g. tcp://host:8786), over that cluster's workers. ranges default to
    `config.sim.uncertainty`; duration (s) shortens every flight (default: the mission's).
    progress: a bar on stderr (None: only when stderr is a terminal). Each sample depends only
    on its index and `config.sim.seed`, so the results do not depend on the workers."""
    if n < 1:
        raise ValueError("n must be >= 1")
    ranges = ranges or config.sim.uncertainty
    mission = mission or load_mission(config.mission_path())
    seqs = np.random.SeedSequence(config.sim.seed).spawn(n)
    jobs = [(config, mission, ranges, i, seqs[i], duration) for i in range(n)]
    started = time.perf_counter()
    if scheduler:
        stream, workers = _dask_samples(jobs, scheduler)
    else:
        workers = max(1, min(int(workers or 1), n))
        stream = _local_samples(jobs, workers)
    samples: list[McSample] = []
    startup = 0.0
    with _progress_bar(n, progress) as bar:
        for s in stream:
            if not samples:
                startup = time.perf_counter() - started - s.setup_time - s.flight_time
            samples.append(s)
            if on_sample is not None:
                on_sample(s)
            bar.update(1)
    wall = time.perf_counter() - started
    samples.sort(key=lambda s: s.index)
    return McResult(
        samples=tuple(samples),
        success_rate=sum(s.success for s in samples) / n,
        certified_rate=sum(s.certified for s in samples) / n,
        wall_time=wall,
        workers=workers,
        position_tolerance=ranges.position_tolerance,
        attitude_tolerance=ranges.attitude_tolerance,
        startup=max(startup, 0.0),
    )


_TRUTH_COLUMNS = (
    ("bar_mass", "bar_mass_kg"),
    ("cable_lengths", ("cable_length_1_m", "cable_length_2_m")),
    ("vehicle_masses", ("vehicle_mass_1_kg", "vehicle_mass_2_kg")),
    ("attitude_gain", "attitude_gain_per_s"),
    ("thrust_loss_per_minute", "thrust_loss_per_minute"),
    ("mocap_noise", "mocap_noise_m"),
    ("mocap_latency", "mocap_latency_s"),
)


def _sample_row(s: McSample) -> dict[str, object]:
    row: dict[str, object] = {
        "index": s.index,
        "success": int(s.success),
        "certified": int(s.certified),
        "position_error_m": s.position_error,
        "attitude_error_rad": s.attitude_error,
        "max_cable_angle_rad": s.max_cable_angle,
    }
    for key, cols in _TRUTH_COLUMNS:
        if isinstance(cols, tuple):
            row.update(zip(cols, s.truth[key], strict=True))
        else:
            row[cols] = s.truth[key]
    row["error"] = s.error
    return row


def write_samples_csv(result: McResult, path: Path) -> None:
    """The per-run table (one row per sample in index order: outcome, errors, the drawn
    truth; SI units in the column names) as CSV, floats written exactly (repr)."""
    rows = [_sample_row(s) for s in result.samples]
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)


def _finite(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def monte_carlo_json(result: McResult) -> dict:
    """The sweep as JSON-ready data (NaN -> null): rates, tolerances, workers, wall time and
    every sample's row as `write_samples_csv` writes it."""
    return {
        "runs": len(result.samples),
        "success_rate": result.success_rate,
        "certified_rate": result.certified_rate,
        "position_tolerance_m": result.position_tolerance,
        "attitude_tolerance_rad": result.attitude_tolerance,
        "workers": result.workers,
        "wall_time_s": result.wall_time,
        "startup_s": result.startup,
        "mean_setup_s": result.mean_times()[0],
        "mean_flight_s": result.mean_times()[1],
        "mean_cpu_s": result.mean_times()[2],
        "samples": [
            {k: _finite(v) if isinstance(v, float) else v for k, v in _sample_row(s).items()}
            for s in result.samples
        ],
    }


def _truth_line(t: dict) -> str:
    lengths = t["cable_lengths"]
    return (
        f"m={t['bar_mass']:.3f} kg, l=({lengths[0]:.3f}, {lengths[1]:.3f}) m, "
        f"M=({t['vehicle_masses'][0]:.3f}, {t['vehicle_masses'][1]:.3f}) kg, "
        f"k_theta={t['attitude_gain']:.2f}/s, drain={100 * t['thrust_loss_per_minute']:.1f} %/min, "
        f"noise={1000 * t['mocap_noise']:.2f} mm, latency={1000 * t['mocap_latency']:.1f} ms"
    )


def format_monte_carlo(result: McResult) -> str:
    """The sweep's report: success rate, certified rate, the worst samples and their truth."""
    n = len(result.samples)
    ok = sum(s.success for s in result.samples)
    lines = [
        f"monte carlo: {ok}/{n} succeeded ({100 * result.success_rate:.1f} %), "
        f"tolerances {100 * result.position_tolerance:.1f} cm, "
        f"{math.degrees(result.attitude_tolerance):.1f} deg (set-point phases) at phase ends; "
        f"linear certificate of the drawn truth passes for {100 * result.certified_rate:.1f} %",
    ]
    for key, label, scale, unit in (
        ("position_error", "worst position error", 100.0, "cm"),
        ("attitude_error", "worst attitude error", math.degrees(1.0), "deg"),
        ("max_cable_angle", "largest cable angle", math.degrees(1.0), "deg"),
    ):
        s = result.worst(key)
        val = getattr(s, key)
        shown = "run failed" if math.isnan(val) else f"{scale * val:.2f} {unit}"
        lines.append(f"{label}: {shown} (sample {s.index}: {_truth_line(s.truth)})")
    failed = [s for s in result.samples if s.error]
    if failed:
        lines.append(
            f"{len(failed)} runs did not finish, e.g. sample {failed[0].index}: {failed[0].error}"
        )
    setup, flight, _cpu = result.mean_times()
    lines.append(
        f"wall time {result.wall_time:.1f} s on {result.workers} workers (start-up "
        f"{result.startup:.1f} s; per run {1e3 * setup:.0f} ms setup + {flight:.2f} s flight)"
    )
    return "\n".join(lines)


def check_monte_carlo(
    config: Config,
    mission: Mission,
    certificate_text: str,
    n: int,
    as_json: bool = False,
    scheduler: str | None = None,
    workers: int | None = None,
    csv_path: Path | None = None,
    min_success: float = 0.95,
) -> tuple[str, int]:
    """`check --monte-carlo N`: the sweep after the certificate. Returns the text to print
    (with `as_json`, the certificate's JSON object gains a "monte_carlo" member, so stdout
    stays one JSON document) and exit code 1 when the success rate is below `min_success`."""
    if not 0.0 <= min_success <= 1.0:
        raise ConfigError(f"--min-success: {min_success} is not a fraction in [0, 1]")
    mc = run_monte_carlo(
        config, n, mission=mission, scheduler=scheduler, workers=workers or os.cpu_count()
    )
    if csv_path is not None:
        write_samples_csv(mc, csv_path)
    code = 0 if mc.success_rate >= min_success else 1
    if as_json:
        doc = json.loads(certificate_text)
        doc["monte_carlo"] = {**monte_carlo_json(mc), "min_success": min_success}
        return json.dumps(doc, indent=2), code
    verdict = (
        f"success rate {100 * mc.success_rate:.1f} % "
        + (">=" if code == 0 else "<")
        + f" the required {100 * min_success:.1f} %"
        + ("" if code == 0 else ": FAILED")
    )
    lines = [certificate_text, format_monte_carlo(mc), verdict]
    if csv_path is not None:
        lines.append(f"per-run table: {csv_path}")
    return "\n".join(lines), code
