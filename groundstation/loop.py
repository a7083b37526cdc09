"""The one control loop: flight, dry run, fast simulation and replay differ only in its ends.

Per mocap frame: estimate (PoseFrame -> SystemState), take the set-point, let the supervisor
decide, run the controller, map forces to RC PWM, send, record. The loop owns no I/O of its
own: sources, sinks, clock and recorder are passed in (docs/architecture.md).
"""

from __future__ import annotations

import time
from array import array
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from groundstation.signals import ControlOutput, RcCommand, Setpoint, SystemState, direct_init
from mocap.frames import MocapSource, PoseFrame

__all__ = [
    "Actuator",
    "Clock",
    "CommandSink",
    "Controller",
    "Decision",
    "Loop",
    "LoopResult",
    "StateEstimator",
    "Supervisor",
    "Tick",
    "TickObserver",
    "TickRecorder",
    "WallClock",
]


class Clock(Protocol):
    """A time source (s) for the sources that stamp frames: simulated clocks read the world,
    wall clocks are monotonic. The loop itself takes each tick's time from its frame."""

    def now(self) -> float: ...


class WallClock:
    """Monotonic wall time in seconds since construction."""

    def __init__(self) -> None:
        self._t0 = time.monotonic()

    def now(self) -> float:
        return time.monotonic() - self._t0


class CommandSink(Protocol):
    """Where RC commands go: MAVLink links, the simulated vehicles, or nowhere (replay)."""

    def send(self, commands: Sequence[RcCommand]) -> None: ...


class StateEstimator(Protocol):
    """Mocap frames to the system's state, with explicit state (`control.estimator.Estimator`):
    `step` folds one frame in and returns the estimate at loop time t (s)."""

    def initial_state(self) -> Any: ...

    def step(self, state: Any, frame: PoseFrame, t: float) -> tuple[Any, SystemState]: ...


class Actuator(Protocol):
    """The law's forces to RC commands (`control.actuation.Actuation`): one `RcCommand` per
    vehicle at loop time t (s) from (n, 3) forces (N, world) and (n,) headings (rad)."""

    def command(
        self, t: float, force: np.ndarray, headings: np.ndarray
    ) -> tuple[RcCommand, ...]: ...


class Controller(Protocol):
    """A control law with explicit state: `step` returns the new state and the output."""

    def initial_state(self) -> Any: ...

    def step(
        self, state: Any, x: SystemState, sp: Setpoint, dt: float, integrate: bool = True
    ) -> tuple[Any, ControlOutput]: ...


@direct_init
@dataclass(frozen=True)
class Decision:
    """The supervisor's word for one tick.

    integrate: False freezes the integral (hold).  setpoint: replaces the mission's (hold,
    landing).  commands: replace the actuation's RC commands (e.g. release); None keeps them.
    stop: end the loop after this tick.
    """

    integrate: bool = True
    setpoint: Setpoint | None = None
    commands: tuple[RcCommand, ...] | None = None
    stop: bool = False


class Supervisor(Protocol):
    """The loop's supervisor: per tick, may replace the set-point and the commands, or stop
    the loop (in flight `FlightSupervisor`, around the `FailsafeMachine` state machine)."""

    def decide(self, t: float, frame: PoseFrame, x: SystemState, sp: Setpoint) -> Decision: ...


@direct_init
@dataclass(frozen=True)
class Tick:
    """Everything one tick saw and did (what observers and the recorder get)."""

    t: float
    frame: PoseFrame
    state: SystemState
    setpoint: Setpoint
    output: ControlOutput
    commands: tuple[RcCommand, ...]
    decision: Decision
    latency: float  # s of wall time from frame receipt to commands sent
    missed: bool = False  # the tick's latency was over the loop's deadline


class TickObserver(Protocol):
    def __call__(self, tick: Tick) -> None: ...


class TickRecorder(Protocol):
    """Where the loop records each tick, in one call (`Recorder.write_tick`, a replay's tap):
    the `Tick` (its frame, state, set-point, output, the commands sent, the supervisor's word,
    latency and deadline miss), the world's truth (simulation) and whether the scene is due
    (every `Loop.scene_period` of loop time, valid states only)."""

    def write_tick(
        self,
        tick: Tick,
        *,
        truth: Callable[[], Mapping[str, tuple[np.ndarray, np.ndarray]]] | None = None,
        rc_prefix: str = "/rc",
        scene: bool = False,
    ) -> None: ...


@dataclass
class LoopResult:
    ticks: int = 0
    deadline_misses: int = 0
    invalid_ticks: int = 0
    # 8 bytes a tick (a list would hold 32): 1.4 MB for 30 min at 100 Hz
    latencies: array[float] = field(default_factory=lambda: array("d"))


_CONTINUE = Decision()


@dataclass
class Loop:
    """The loop's parts. `recorder` gets each tick in one `write_tick` call; `truth`
    (simulation only) taps the world's true poses for the log; `rc_prefix` is where commands
    are recorded (``/rc`` in flight, ``/replay/rc`` in replay).
    """

    source: MocapSource
    estimator: StateEstimator
    controller: Controller
    actuation: Actuator
    sink: CommandSink
    setpoints: Callable[[float], Setpoint]
    recorder: TickRecorder | None = None
    supervisor: Supervisor | None = None
    truth: Callable[[], Mapping[str, tuple[np.ndarray, np.ndarray]]] | None = None
    observers: Sequence[TickObserver] = ()
    rc_prefix: str = "/rc"
    deadline: float = 0.005
    scene_period: float = 0.05
    latency_clock: Callable[[], float] = time.perf_counter
    latency_from_receipt: bool = False  # flight: measure from the frame's receive_time
    controller_state: Any = None

    def run(self, until: float | None = None) -> LoopResult:
        """Run until the source ends, the supervisor stops, or the clock passes `until`."""
        result = LoopResult()
        est_state = self.estimator.initial_state()
        ctl_state = self.controller_state
        if ctl_state is None:
            ctl_state = self.controller.initial_state()
        prev_capture: float | None = None
        # bound methods and settings as locals: this runs at the mocap rate, as fast as the
        # CPU allows in simulation
        clock, estimate, setpoints = self.latency_clock, self.estimator.step, self.setpoints
        decide = self.supervisor.decide if self.supervisor is not None else None
        control, command, send = self.controller.step, self.actuation.command, self.sink.send
        record = self._tick_recording()
        observers = tuple(self.observers)
        deadline, from_receipt = self.deadline, self.latency_from_receipt
        record_latency = result.latencies.append
        ticks = misses = invalid = 0  # counted here, stored in `result` at the end
        for frame in self.source.frames():
            t = frame.receive_time  # the tick's time: replays reproduce it exactly
            started = t if from_receipt else clock()
            est_state, x = estimate(est_state, frame, t)
            sp = setpoints(t)
            decision = _CONTINUE
            if decide is not None:
                decision = decide(t, frame, x, sp)
                if decision.setpoint is not None:
                    sp = decision.setpoint
            capture = frame.capture_time
            dt = 0.0
            if capture > _NO_CAPTURE:  # a frame with every body lost may carry no capture time
                dt = 0.0 if prev_capture is None else capture - prev_capture
                prev_capture = capture
            commands = None
            if x.valid:
                ctl_state, out = control(ctl_state, x, sp, dt, decision.integrate)
                commands = command(t, out.force, x.yaw_uav)
            else:
                invalid += 1
                out = _zero_output(t)
            if decision.commands is not None:
                commands = decision.commands
            if commands is not None:
                send(commands)
            latency = clock() - started
            ticks += 1
            record_latency(latency)
            missed = latency > deadline
            misses += missed
            if record is not None or observers:
                sent = tuple(commands) if commands is not None else ()
                tick = Tick(t, frame, x, sp, out, sent, decision, latency, missed)
                if record is not None:
                    record(tick)
                for obs in observers:
                    obs(tick)
            if decision.stop or (until is not None and t >= until):
                break
        result.ticks, result.deadline_misses, result.invalid_ticks = ticks, misses, invalid
        return result

    def _tick_recording(self) -> Callable[..., None] | None:
        """The loop's one recording call per tick (None without a recorder): the recorder's
        `write_tick`, with the scene due every `scene_period` of loop time (valid states)."""
        rec = self.recorder
        if rec is None:
            return None
        write_tick, truth = rec.write_tick, self.truth
        rc_prefix, period = self.rc_prefix, self.scene_period
        next_scene = 0.0

        def record(tick: Tick) -> None:
            nonlocal next_scene
            scene = tick.t >= next_scene and tick.state.valid
            if scene:
                next_scene = tick.t + period
            write_tick(tick, truth=truth, rc_prefix=rc_prefix, scene=scene)

        return record


_NO_CAPTURE = -float("inf")


def _zero_output(t: float) -> ControlOutput:
    z = np.zeros((2, 3))
    return ControlOutput(t=t, force=z, integral=np.zeros(2), position_error=z, velocity_error=z)
