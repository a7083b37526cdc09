"""The loop's middle, built from a config: estimator, controller, actuation, set-points.

Flight, dry run, simulation and replay all build these the same way, so a replay with the
flight's config recomputes the flight's commands exactly; building them loads the compiled
kernels they run (`groundstation.control.warm.warm_flight_kernels`), so no tick waits for
one.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from groundstation.config import Config, ConfigError, Mission, to_plain
from groundstation.control.actuation import Actuation
from groundstation.control.admittance import build_admittance_controller
from groundstation.control.estimator import Estimator, EstimatorParams
from groundstation.control.pid_law import (
    LawModel,
    PidGains,
    PidLaw,
    PidSaturation,
    PidState,
)
from groundstation.control.setpoints import (
    PlannedSetpoints,
    Target,
    TransitionLimits,
    plan,
)
from groundstation.control.warm import warm_flight_kernels
from groundstation.logs.live import LiveServer
from groundstation.logs.recorder import Recorder
from groundstation.loop import Loop
from groundstation.signals import ControlOutput, Setpoint, SystemState
from sitl.model.params import arducopter_params

__all__ = [
    "MissionSetpoints",
    "PidController",
    "Pipeline",
    "TargetSetpoints",
    "build_pipeline",
    "check_mission",
    "law_model",
    "record_setup",
    "recorder_for",
]


def law_model(config: Config) -> LawModel:
    """The system as the law knows it, with the law's bar mass (`controller.bar_mass`)."""
    s = config.system
    return LawModel(
        gravity=s.gravity,
        vehicle_masses=s.vehicle_masses,
        cable_lengths=s.cable_lengths,
        attachments=s.attachments,
        bar_mass=config.controller.bar_mass,
    )


class MissionSetpoints:
    """The mission's targets as a smooth set-point of time (groundstation/control/setpoints.py)."""

    def __init__(self, mission: Mission, config: Config) -> None:
        tr = config.controller.transition
        self.targets = tuple(Target(t.t, t.position, t.direction) for t in mission.targets)
        self.limits = TransitionLimits(tr.max_speed, tr.max_yaw_rate, tr.min_duration)
        # planned once (fails early on a bad mission); as setpoint_at / setpoint_rate_at
        self._planned = PlannedSetpoints(plan(self.targets, self.limits))

    def __call__(self, t: float) -> Setpoint:
        return self._planned.setpoint(t)

    def rate(self, t: float) -> Any:
        return self._planned.rate_at(t)

    @property
    def settled_at(self) -> float:
        """When the last transition ends (s): the set-point is still from then on."""
        last = self._planned.transitions[-1]
        return last.t0 + last.duration


class TargetSetpoints:
    """The mission's targets held, not blended: from each target's time its position and
    direction (None keeps the previous). The admittance law moves its forcing input from the
    old π̄_A to the new one by (19) itself, so the set-point may jump."""

    def __init__(self, mission: Mission) -> None:
        self.times: list[float] = []
        self.values: list[tuple[np.ndarray, np.ndarray]] = []
        p: Any = None
        n: Any = None
        for tg in mission.targets:
            p = np.asarray(tg.position, dtype=float) if tg.position is not None else p
            if tg.direction is not None:
                d = np.asarray(tg.direction, dtype=float)
                n = d / np.linalg.norm(d)
            self.times.append(tg.t)
            self.values.append((p, n))

    def __call__(self, t: float) -> Setpoint:
        k = max(0, int(np.searchsorted(self.times, t, side="right")) - 1)
        p, n = self.values[k]
        return Setpoint(t, p, n)

    def rate(self, t: float) -> None:
        """Held targets have no rate (the law does not use one)."""
        return None

    @property
    def settled_at(self) -> float:
        """The last target's time (s): the set-point is still from then on."""
        return self.times[-1]


class PidController:
    """The law (43) with its integral's starting value; v_i* from the set-point's own rate."""

    def __init__(self, law: PidLaw, xi0: np.ndarray | None) -> None:
        self.law = law
        self.xi0 = xi0

    def initial_state(self) -> PidState:
        return self.law.initial_state(self.xi0)

    def step(
        self, state: PidState, x: SystemState, sp: Setpoint, dt: float, integrate: bool = True
    ) -> tuple[PidState, ControlOutput]:
        return self.law.step_rates(state, x, sp, dt, integrate, sp.v, sp.n_dot)


@dataclass(frozen=True)
class Pipeline:
    """The loop's middle; `loop` joins it to a run's ends (sim, fly, replay, bench).
    `setpoints`: the mission's, or None (a flight's come with its lift-off, `loop`'s)."""

    estimator: Estimator
    controller: Any
    actuation: Actuation
    setpoints: Any

    def loop(self, source: Any, sink: Any, **ends: Any) -> Loop:
        """A `Loop` with this pipeline in the middle; `ends` are Loop's other fields
        (recorder, supervisor, observers, setpoints to replace the mission's, ...)."""
        if ends.get("setpoints") is None:
            if self.setpoints is None:
                raise ValueError("a pipeline built without a mission needs the loop's setpoints")
            ends["setpoints"] = self.setpoints
        return Loop(
            source=source,
            estimator=self.estimator,
            controller=self.controller,
            actuation=self.actuation,
            sink=sink,
            **ends,
        )


def recorder_for(
    config: Config, path: Path, threaded: bool = False, live: LiveServer | None = None
) -> Recorder:
    """The MCAP recorder as `config.recorder` and the system's geometry (for the scene) say;
    `live` (a `LiveServer`) also gets every message; `threaded`: the caller only queues its
    calls (`Recorder`'s `threaded`)."""
    r = config.recorder
    return Recorder(
        path,
        chunk_size=r.chunk_size,
        flush_period=r.flush_period,
        scene_rate=r.scene_rate,
        attachments=config.system.attachments,
        bar_length=config.system.bar_length,
        live=live,
        threaded=threaded,
        writer=r.writer,
        truth_rate=r.truth_rate,
    )


def record_setup(recorder: Recorder, t: float, config: Config, mission: Mission) -> None:
    """What a log needs to be replayed: the resolved config and the mission."""
    recorder.write_config(t, to_plain(config))
    recorder.write_json("/mission", t, to_plain(mission), "groundstation.Mission")


def check_mission(config: Config, mission: Mission) -> None:
    """ConfigError if the config's law cannot fly the mission: the PID law needs every n*
    horizontal (P&D Remark 1)."""
    if config.controller.type != "pid":
        return
    for k, tg in enumerate(mission.targets):
        if tg.direction is not None and abs(tg.direction[2]) > 1e-9:
            raise ConfigError(
                f"targets.{k}.direction: the PID law needs a horizontal n* (Remark 1)"
            )


def build_pipeline(config: Config, mission: Mission | None) -> Pipeline:
    """Estimator, controller, actuation and set-points exactly as the config says, their
    kernels loaded (`warm_flight_kernels`, the one warm-up). Without a mission (a flight: its
    set-points start where the bar rests, `groundstation.flight.assemble`) the pipeline has
    no set-points."""
    c = config.controller
    warm_flight_kernels(config.controller.type)
    estimator = Estimator(
        EstimatorParams(
            attachments=config.system.attachments,
            bar_axis=config.mocap.bar_axis,
            velocity_cutoff_hz=config.estimator.velocity_cutoff_hz,
            latency_compensation=config.estimator.latency_compensation,
            max_gap=config.estimator.max_gap,
        )
    )
    if c.type == "pid":
        setpoints: Any = None
        if mission is not None:
            check_mission(config, mission)
            setpoints = MissionSetpoints(mission, config)
        law = PidLaw(
            PidGains(c.gains.kp, c.gains.kd, c.gains.ki_z, c.gains.k_psi),
            PidSaturation(c.saturation.p, c.saturation.d, c.saturation.i_z),
            law_model(config),
            windup_fraction=c.windup_fraction,
            integrand_bound=c.integrand_bound,
        )
        xi0 = None
        if c.integral_init_bar_mass is not None and c.gains.ki_z > 0.0:
            xi0 = law.steady_integral(c.integral_init_bar_mass)
        controller: Any = PidController(law, xi0)
    else:
        # held targets: the law's (19) moves pi_A (a flight's come with its lift-off)
        setpoints = None if mission is None else TargetSetpoints(mission)
        controller = build_admittance_controller(config, setpoints)
    actuation = Actuation([arducopter_params(v) for v in config.vehicles])
    return Pipeline(estimator, controller, actuation, setpoints)
