"""The fast simulation: the loop with in-process simulated mocap and vehicles sharing one
plant on a simulated clock, as fast as the CPU allows (docs/architecture.md).
"""

from __future__ import annotations

import functools
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from groundstation.config import Config, Mission
from groundstation.logs.live import LiveServer, RealTimePacer
from groundstation.logs.recorder import Recorder, RecordingStopped
from groundstation.loop import Loop, Tick
from groundstation.pipeline import build_pipeline, record_setup, recorder_for
from groundstation.sim.elastic import TognonRecorder, build_elastic_world
from groundstation.sim.supervisor import SimFailsafe, SimSupervisor
from groundstation.summary import PhaseStats, PhaseSummary, format_phases
from mocap.geometry import cable_angle
from sitl.kernels import compiled
from sitl.model.params import battery_params, rigid_params, vehicle_params
from sitl.world.lockstep import SimMocapSource, SimVehicleLinks
from sitl.world.rigid_world import Impulse, World, WorldParams

__all__ = [
    "FloorContact",
    "SimAssembly",
    "SimResult",
    "assemble_simulation",
    "bar_and_cable_angle",
    "build_world",
    "format_summary",
    "run_assembled",
    "run_simulation",
]


def world_params(config: Config, mission: Mission) -> WorldParams:
    """The simulator's truth (sitl/model/params.py) and the mission's impulses."""
    sim = config.sim
    return WorldParams(
        rigid=rigid_params(config),
        vehicles=vehicle_params(config),
        battery=battery_params(sim),
        attitude_gain=sim.attitude_gain or config.system.attitude_gain,
        headings=sim.headings,
        step=sim.step,
        impulses=tuple(Impulse(d.t, d.body, d.impulse) for d in mission.disturbances),
        floor=sim.floor,  # the bar and the vehicles rest on it (sitl/world/rigid_world.py)
        bar_length=config.system.bar_length,
        vehicle_rest_height=sim.elastic.vehicle_rest_height,
    )


def build_world(config: Config, mission: Mission) -> World:
    """A world airborne at the mission's first set-point (the rigid model starts airborne);
    with ``sim.plant: elastic`` the elastic world of T (1)-(2) (docs/tognon.md)."""
    if config.sim.plant == "elastic":
        return build_elastic_world(config, mission)  # type: ignore[return-value]
    first = mission.targets[0]
    return World.airborne(
        world_params(config, mission), np.array(first.position), np.array(first.direction)
    )


@dataclass(frozen=True)
class SimResult:
    phases: tuple[PhaseSummary, ...]
    duration: float
    wall_time: float
    ticks: int
    log_path: Path | None
    final_integral: tuple[float, float]
    max_position_error_after: float = math.nan
    history: dict = field(default_factory=dict)
    recording_stopped: RecordingStopped | None = None  # a write error stopped the log
    failsafe: SimFailsafe | None = None  # the supervisor's landing that ended the run
    floor: FloorContact | None = None  # the bar came down on the floor

    @property
    def real_time_factor(self) -> float:
        return self.duration / self.wall_time if self.wall_time > 0 else math.inf


@dataclass(frozen=True)
class FloorContact:
    """The bar on the floor in a fast simulation (sitl/world/rigid_world.py): when it first
    came down (s), how often, and whether it lies there at the end."""

    first: float
    count: int
    resting: bool

    def describe(self) -> str:
        """One line for the summary (the floor is physics; the supervisor's "bar down" lands
        a run whose bar comes down unplanned, groundstation/flight/failsafe.py)."""
        then = (
            "lies there at the end"
            if self.resting
            else "rested there until the vehicles lifted it again"
        )
        return (
            f"floor: the bar came down on it at {self.first:.2f} s ({self.count}x) and {then}, "
            "cables slack"
        )


def bar_and_cable_angle(x: np.ndarray, d: np.ndarray, p: np.ndarray, n: np.ndarray) -> float:
    """The larger `cable_angle` (rad from vertical) of the two cables of the plant state x
    (24 floats, `sitl.model.rigid.to_flat` order; attachments d), the true positions' q_i =
    p_i - (p + d_i n); the bar's p and n into `p` and `n` (compiled in `_tick_kernel`)."""
    angle = -math.inf
    for i in range(2):
        di = d[i]
        r0 = x[12 + 3 * i] - (x[0] + di * x[6])
        r1 = x[13 + 3 * i] - (x[1] + di * x[7])
        r2 = x[14 + 3 * i] - (x[2] + di * x[8])
        a = cable_angle(r2 / math.sqrt(r0 * r0 + r1 * r1 + r2 * r2))
        if a > angle:  # max(angle, a)
            angle = a
    for j in range(3):
        p[j] = x[j]
        n[j] = x[6 + j]
    return angle


@functools.cache
def _tick_kernel() -> Callable[[np.ndarray, np.ndarray, np.ndarray, np.ndarray], float]:
    return compiled(bar_and_cable_angle, cable_angle=compiled(cable_angle))


class _History:
    """The summary's tick observer: per tick the plant's truth (bar pose, cable angles) and
    the commands into `PhaseStats` (whose memory does not grow with the flight's length);
    with `keep` also kept in lists (of plain floats) for tests (`keep_history`)."""

    def __init__(self, world: World, stats: PhaseStats) -> None:
        self.world = world
        self.stats = stats
        self.keep = False
        self._d = np.array([float(d) for d in world.params.rigid.attachments])
        self._view: np.ndarray | None = getattr(world, "state_view", None)  # rigid World's
        self._p, self._n = np.zeros(3), np.zeros(3)
        self._cables = _tick_kernel()
        self._add = stats.add
        self.t: list[float] = []
        self.p: list[tuple[float, ...]] = []
        self.n: list[tuple[float, ...]] = []
        self.sp_p: list[np.ndarray] = []
        self.sp_n: list[np.ndarray] = []
        self.cable: list[float] = []
        self.pwm_lo: list[int] = []
        self.pwm_hi: list[int] = []
        self.xi: list[np.ndarray] = []

    def __call__(self, tick: Tick) -> None:
        x = self._view
        if x is None:
            x = np.array(self.world.state_floats())
        p, n = self._p, self._n
        angle = self._cables(x, self._d, p, n)
        cmds = tick.commands
        if len(cmds) == 2 and len(a := cmds[0].channels) >= 4 and len(b := cmds[1].channels) >= 4:
            lo = min(a[0], a[1], a[2], a[3], b[0], b[1], b[2], b[3])
            hi = max(a[0], a[1], a[2], a[3], b[0], b[1], b[2], b[3])
        else:
            vals = [c for cmd in cmds for c in cmd.channels[:4]]
            lo, hi = (min(vals), max(vals)) if vals else (0, 0)
        sp = tick.setpoint
        self._add(tick.t, p, n, sp.p, sp.n, angle, lo, hi, tick.output.integral)
        if not self.keep:
            return
        self.t.append(tick.t)
        self.p.append(tuple(p.tolist()))
        self.n.append(tuple(n.tolist()))
        self.sp_p.append(sp.p)
        self.sp_n.append(sp.n)
        self.cable.append(angle)
        self.pwm_lo.append(lo)
        self.pwm_hi.append(hi)
        self.xi.append(tick.output.integral)

    def arrays(self) -> dict[str, np.ndarray]:
        return {
            "t": np.array(self.t),
            "p": np.array(self.p),
            "n": np.array(self.n),
            "sp_p": np.array(self.sp_p),
            "sp_n": np.array(self.sp_n),
            "cable_angle": np.array(self.cable),
            "pwm_min": np.array(self.pwm_lo),
            "pwm_max": np.array(self.pwm_hi),
            "xi": np.array(self.xi),
        }


def _plant_observers(config: Config, world: World, recorder: Recorder | None) -> tuple:
    """The elastic plant's ``/tognon`` channel (T Fig. 6's quantities) when logging."""
    if recorder is None or config.sim.plant != "elastic" or not config.recorder.truth:
        return ()
    return (TognonRecorder(config, world, recorder),)  # type: ignore[arg-type]


@dataclass
class SimAssembly:
    """One fast simulation's parts, wired but not run (`run_simulation`, the bench)."""

    world: World
    source: SimMocapSource
    recorder: Recorder | None
    history: _History
    loop: Loop
    duration: float
    log_path: Path | None
    supervisor: SimSupervisor | None = None


def assemble_simulation(
    config: Config,
    mission: Mission,
    log_path: Path | None,
    duration: float | None,
    live: LiveServer | None = None,
    realtime: bool = False,
) -> SimAssembly:
    """The world, its simulated mocap and vehicles, the recorder (if `log_path`, teed to
    `live`) and the loop of one fast simulation of `duration` s (default: the mission's);
    `realtime` paces the loop to wall time."""
    duration = mission.duration if duration is None else duration
    world = build_world(config, mission)
    pipe = build_pipeline(config, mission)
    rng = np.random.default_rng(config.sim.seed)
    m = config.sim.mocap
    source = SimMocapSource(
        world,
        rate_hz=config.mocap.rate,
        duration=duration,
        latency=m.latency,
        position_noise=m.position_noise,
        angle_noise=m.angle_noise,
        rng=rng,
    )
    history = _History(world, PhaseStats(mission, duration))
    recorder = None
    if log_path is not None:
        log_path = Path(log_path)
        log_path.parent.mkdir(parents=True, exist_ok=True)
        recorder = recorder_for(config, log_path, live=live)
        record_setup(recorder, 0.0, config, mission)
        for ev in mission_events(mission, duration):
            recorder.write_event(*ev)
    supervisor = SimSupervisor(config, world, recorder)
    loop = pipe.loop(
        source,
        SimVehicleLinks(world),
        recorder=recorder,
        supervisor=supervisor,
        truth=world.truth if (recorder is not None and config.recorder.truth) else None,
        observers=(
            history,
            *_plant_observers(config, world, recorder),
            *((RealTimePacer(),) if realtime else ()),
        ),
        scene_period=1.0 / config.recorder.scene_rate,
        # the loop clock is the world's: a tick's latency is simulated time from the frame's
        # receipt to the commands (0: the simulated ground station computes instantly), so
        # the same seed writes the same log (wall time would differ from run to run)
        latency_clock=lambda: world.t,
        latency_from_receipt=True,
    )
    return SimAssembly(world, source, recorder, history, loop, duration, log_path, supervisor)


def run_assembled(a: SimAssembly, mission: Mission, keep_history: bool) -> SimResult:
    """Run an assembled simulation to its end; its per-phase summary."""
    a.history.keep = keep_history
    started = time.perf_counter()
    try:
        result = a.loop.run()
    finally:
        a.source.close()
        if a.recorder is not None:
            a.recorder.close()
    wall = time.perf_counter() - started
    stopped = a.recorder.stopped if a.recorder is not None else None
    last = a.history.stats.last  # (t, p, n, sp_p, sp_n, xi)
    xi = last[5] if last is not None else np.zeros(2)
    phases = a.history.stats.phases()
    failsafe = a.supervisor.failsafe if a.supervisor is not None else None
    if failsafe is not None:  # the run ended there: so does its last phase
        end = failsafe.event.t
        phases = [replace(ph, end=min(ph.end, end)) for ph in phases if ph.start <= end]
    first = getattr(a.world, "first_touchdown", None)  # the rigid world's floor
    floor = None
    if first is not None:
        floor = FloorContact(first, a.world.touchdowns, a.world.grounded)
    return SimResult(
        phases=tuple(phases),
        duration=a.duration if failsafe is None else failsafe.event.t,
        wall_time=wall,
        ticks=result.ticks,
        log_path=a.log_path,
        final_integral=(float(xi[0]), float(xi[1])),
        history=a.history.arrays() if keep_history else {},
        recording_stopped=stopped,
        failsafe=failsafe,
        floor=floor,
    )


def mission_events(mission: Mission, duration: float) -> list[tuple[float, str, str, str]]:
    """The mission's phases and disturbances as /events records (t, level, name, text)."""
    out = []
    for i, tg in enumerate(mission.targets):
        what = []
        if tg.position is not None:
            what.append("p*=(" + ", ".join(f"{v:g}" for v in tg.position) + ") m")
        if tg.direction is not None:
            what.append("n*=(" + ", ".join(f"{v:g}" for v in tg.direction) + ")")
        if tg.t < duration:
            out.append((tg.t, "info", "mission", f"phase {i + 1}: " + ", ".join(what)))
    for d in mission.disturbances:
        if d.t < duration:
            imp = ", ".join(f"{v:g}" for v in d.impulse)
            out.append((d.t, "info", "mission", f"impulse on {d.body}: ({imp}) N s"))
    return sorted(out)


def run_simulation(
    config: Config,
    mission: Mission,
    log_path: Path | None = None,
    duration: float | None = None,
    keep_history: bool = False,
    live: LiveServer | None = None,
    realtime: bool = False,
) -> SimResult:
    """Fly the mission in the fast simulation; write an MCAP log if `log_path` is given (and
    tee it to `live`); `realtime` paces the loop to wall time."""
    assembly = assemble_simulation(config, mission, log_path, duration, live, realtime)
    return run_assembled(assembly, mission, keep_history)


def format_summary(result: SimResult) -> str:
    """The per-phase table `groundstation sim` prints."""
    lines = [format_phases(result.phases)]
    lines.append(
        f"simulated {result.duration:.1f} s in {result.wall_time:.2f} s wall "
        f"(real-time factor {result.real_time_factor:.0f}x, {result.ticks} ticks)"
    )
    if result.floor is not None:
        lines.append(result.floor.describe())
    if result.failsafe is not None:
        lines.append(result.failsafe.describe())
    if result.recording_stopped is not None:
        lines.append(result.recording_stopped.describe())
    if result.log_path is not None:
        lines.append(f"log: {result.log_path}")
    return "\n".join(lines)
