"""The one control loop: flight, dry run, fast simulation and replay differ only in its ends.

Per mocap frame: estimate (PoseFrame -> SystemState), take the set-point, let the supervisor
decide, run the controller, map forces to RC PWM, send, record. The loop owns no I/O of its
own: sources, sinks, clock and recorder are passed in (docs/architecture.md).
"""

from __future__ import annotations

import time
from array import array
from collections.abc import Callable, Iterator, Mapping, Sequence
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


class TickObserver(Protocol):
    def __call__(self, tick: Tick) -> None: ...


class _Recorder(Protocol):
    def write_frame(self, t: float, frame: PoseFrame, prefix: str = "/mocap") -> None: ...
    def write_truth(self, t: float, poses: Mapping[str, tuple[np.ndarray, np.ndarray]]) -> None: ...
    def write_rc(self, cmd: RcCommand, topic_prefix: str = "/rc") -> None: ...
    def write_control(
        self,
        t: float,
        state: SystemState,
        setpoint: Setpoint,
        out: ControlOutput,
        extra: Mapping[str, float] | None = None,
    ) -> None: ...
    def write_json(self, topic: str, t: float, message: Mapping, schema_name: str) -> None: ...
    def write_scene(self, t: float, state: SystemState, setpoint: Setpoint) -> None: ...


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
    """The loop's parts. `truth` (simulation only) taps the world's true poses for the log;
    `rc_prefix` is where commands are recorded (``/rc`` in flight, ``/replay/rc`` in replay).
    """

    source: MocapSource
    estimator: StateEstimator
    controller: Controller
    actuation: Actuator
    sink: CommandSink
    setpoints: Callable[[float], Setpoint]
    recorder: _Recorder | None = None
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
        ctl_state = (
            self.controller.initial_state()
            if self.controller_state is None
            else self.controller_state
        )
        prev_capture: float | None = None
        next_scene = 0.0
        rec = self.recorder
        # a `Recorder` takes the whole tick in one `write_tick` (others, e.g. the replay's
        # tap, get the per-record calls)
        write_tick = getattr(rec, "write_tick", None)
        # bound methods and settings as locals: this runs at the mocap rate, as fast as the
        # CPU allows in simulation
        clock = self.latency_clock
        estimate = self.estimator.step
        setpoints = self.setpoints
        decide = self.supervisor.decide if self.supervisor is not None else None
        control = self.controller.step
        command = self.actuation.command
        send = self.sink.send
        truth = self.truth
        observers = tuple(self.observers)
        deadline, rc_prefix, scene_period = self.deadline, self.rc_prefix, self.scene_period
        record_latency = result.latencies.append
        frames: Iterator[PoseFrame] = self.source.frames()
        from_receipt = self.latency_from_receipt
        no_capture = -_INF
        ticks = misses = invalid = 0  # counted here, stored in `result` at the end
        for frame in frames:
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
            if capture > no_capture:  # a frame with every body lost may carry no capture time
                dt = 0.0 if prev_capture is None else capture - prev_capture
                prev_capture = capture
            else:
                dt = 0.0
            if x.valid:
                ctl_state, out = control(ctl_state, x, sp, dt, decision.integrate)
                commands = command(t, out.force, x.yaw_uav)
            else:
                invalid += 1
                out = _zero_output(t)
                commands = None
            if decision.commands is not None:
                commands = decision.commands
            if commands is not None:
                send(commands)
            latency = clock() - started
            ticks += 1
            record_latency(latency)
            missed = latency > deadline
            misses += missed
            sent = commands if commands is not None else ()
            if write_tick is not None:  # a Recorder: the whole tick in one call
                write_tick(
                    t, frame, x, sp, out, sent, latency, missed, integrate=decision.integrate,
                    own_commands=decision.commands, truth=truth, rc_prefix=rc_prefix,
                )  # fmt: skip
            elif rec is not None:
                rec.write_frame(t, frame)
                if truth is not None:
                    rec.write_truth(t, truth())
                for cmd in sent:
                    rec.write_rc(cmd, rc_prefix)
                rec.write_control(t, x, sp, out)
                rec.write_json(
                    "/loop/tick",
                    t,
                    {
                        "latency": latency,
                        "deadline_miss": missed,
                        "valid": x.valid,
                        # the supervisor's word and the set-point the law used: a replay
                        # re-applies them (groundstation/logs/replay.py)
                        "integrate": decision.integrate,
                        "released": decision.commands is not None,
                        **_commands_record(decision.commands),
                        "setpoint": _setpoint_record(sp),
                    },
                    "groundstation.Tick",
                )
            if rec is not None and t >= next_scene and x.valid:
                rec.write_scene(t, x, sp)
                next_scene = t + scene_period
            if observers:
                tick = Tick(t, frame, x, sp, out, tuple(sent), decision, latency)
                for obs in observers:
                    obs(tick)
            if decision.stop or (until is not None and t >= until):
                break
        result.ticks, result.deadline_misses, result.invalid_ticks = ticks, misses, invalid
        return result


_INF = float("inf")


def _floats(a: np.ndarray | None) -> list[float] | None:
    return None if a is None else np.asarray(a, dtype=float).tolist()  # floats, as float(v)


def _commands_record(commands: Sequence[RcCommand] | None) -> dict:
    """The supervisor's own commands of a tick, by vehicle, for the replay (none: {})."""
    if commands is None:
        return {}
    return {"commands": {c.vehicle: list(c.channels) for c in commands}}


def _setpoint_record(sp: Setpoint) -> dict:
    return {"p": _floats(sp.p), "n": _floats(sp.n), "v": _floats(sp.v), "n_dot": _floats(sp.n_dot)}


def setpoint_from_record(t: float, rec: Mapping) -> Setpoint:
    """The Setpoint a /loop/tick record carries (inverse of what the loop writes)."""

    def arr(v: list[float] | None) -> np.ndarray | None:
        return None if v is None else np.array(v, dtype=float)

    p, n = np.array(rec["p"], dtype=float), np.array(rec["n"], dtype=float)
    return Setpoint(t, p, n, arr(rec.get("v")), arr(rec.get("n_dot")))


def _zero_output(t: float) -> ControlOutput:
    z = np.zeros((2, 3))
    return ControlOutput(t=t, force=z, integral=np.zeros(2), position_error=z, velocity_error=z)
