"""`groundstation identify`: the vehicles' thrust maps and the bar from flight logs.

From the mocap poses, the RC overrides sent and the law's integral states of one or more logs
(flight, `sim` or `sim --wire` dry runs) this estimates, each with a 95 % interval and its
residual (docs/identify.md):

- each vehicle's hover throttle (MOT_THST_HOVER of its STABILIZE throttle curve) and, when
  the throttle range excites the curve's shape, its thrust at full throttle;
- the bar's mass two ways: the vertical force balance of the three bodies (P&D (6) summed:
  the cable tensions are internal) with the vehicles' own equations (6) to separate the bar
  from the thrust maps; and the integral's steady value through Theorem 5 extended to the
  law's bar mass m^ (docs/stability.md), corrected by the identified thrust map;
- the battery's thrust loss per minute: in the force model, and from the integral's drift at
  a still set-point, beside the logged voltage's slope;
- the mocap latency (receive - capture) and noise, and the attitude loop actually achieved
  (the steady lean gain and k_theta of (36), commanded vs measured tilt).

A log that lacks what an estimate needs gets a message naming what is missing instead of a
number. Frames: world, z up; ArduPilot's NED angles only inside `stabilize_targets`.

This module puts the estimates together (`identify`) and prints their table
(`format_identification`); the parts are in groundstation/analysis/identification/: the log
on a grid (flight_data), the smoothing, the regression statistics, the firmware model, the
force model (force_balance), the integral's estimates, the mocap and attitude loop (sensing),
the results, the patch and the pre-flight check.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from groundstation.analysis.identification.flight_data import FlightData, load_flight
from groundstation.analysis.identification.force_balance import (
    MIN_DRIFT_SPAN,
    MIN_THROTTLE_RANGE,
    Fit,
    fit_samples,
    force_fit,
)
from groundstation.analysis.identification.integral import integral_drift, theorem5_bar_mass
from groundstation.analysis.identification.patch import patch_overrides, write_patch
from groundstation.analysis.identification.preflight import previous_integral_warning
from groundstation.analysis.identification.regression import Z95, pooled
from groundstation.analysis.identification.results import Estimate, Identification
from groundstation.analysis.identification.sensing import (
    attitude_loop,
    mocap_figures,
    voltage_slope,
)
from groundstation.config import Config
from groundstation.logs.read import LogError

# identify's command (groundstation/cli.py) and the pre-flight check of `fly` use these
# names from here: what they do is in the modules named
__all__ = [
    "Estimate",
    "Identification",
    "format_identification",
    "identify",
    "previous_integral_warning",
    "write_patch",
]


@dataclass(frozen=True)
class _Force:
    """The force model's fit (None: `missing` says why), its standard errors by parameter
    and the logs' motor-throttle spread (5-95 %)."""

    fit: Fit | None
    se: Mapping[str, float]
    missing: str
    spread: float


def identify(paths: Sequence[Path | str], config: Config | None = None) -> Identification:
    """Identify from the logs (docs/identify.md). `config`: the config the table compares
    with and the patch amends (default: the first log's). Lost frames are NaN inside; the
    estimates that lack data say so (numpy's warnings about them are silenced)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return _identify(paths, config)


def _identify(paths: Sequence[Path | str], config: Config | None) -> Identification:
    if not paths:
        raise LogError("identify needs at least one log")
    flights = [load_flight(p) for p in paths]
    base = config or flights[0].config
    runs = [x for x in (fit_samples(d) for d in flights) if x is not None]
    fit, missing, spread = force_fit(runs, base)
    se = (
        {}
        if fit is None
        else {k: math.sqrt(max(fit.cov[j, j], 0.0)) for j, k in enumerate(fit.names)}
    )
    force = _Force(fit, se, missing, spread)
    out = [
        *_thrust_maps(force, base),
        *_bar_masses(force, flights, base),
        *_battery(force, flights, base),
        *_mocap(flights, base),
        *_attitude(flights, base),
    ]
    return Identification(tuple(out), tuple(str(p) for p in paths))


def _thrust_maps(force: _Force, base: Config) -> list[Estimate]:
    """Each vehicle's hover throttle and thrust at full throttle (the force model)."""
    fit, se, missing, spread = force.fit, force.se, force.missing, force.spread
    out: list[Estimate] = []
    v = base.vehicles
    for i in (0, 1):
        name, key = f"uav{i + 1} hover throttle", f"vehicles.{i}.hover_throttle"
        if fit is None:
            out.append(Estimate(name, key, v[i].hover_throttle, None, None, "", missing))
            continue
        note = "" if f"s{i + 1}" in se else "thrust_max held at the config's"
        out.append(
            Estimate(
                name,
                key,
                v[i].hover_throttle,
                fit.theta.h[i],
                fit.quantile * se[f"h{i + 1}"],
                "",
                note,
                fit.rms[1],
            )
        )
    for i in (0, 1):
        name = f"uav{i + 1} thrust max"
        if fit is not None and f"s{i + 1}" in se:
            out.append(
                Estimate(
                    name,
                    f"vehicles.{i}.thrust_max",
                    v[i].thrust_max,
                    fit.theta.s[i] * v[i].thrust_max,
                    fit.quantile * se[f"s{i + 1}"] * v[i].thrust_max,
                    "N",
                )
            )
            continue
        why = missing or (
            f"not separable from the hover throttle: needs a motor-throttle spread >= "
            f"{MIN_THROTTLE_RANGE} (the logs span {spread:.3f}); climbs and descents at "
            "different loads excite the curve's shape (its expo)"
        )
        out.append(Estimate(name, None, v[i].thrust_max, None, None, "N", why))
    return out


def _bar_masses(force: _Force, flights: Sequence[FlightData], base: Config) -> list[Estimate]:
    """The bar's mass from the force balance and through Theorem 5."""
    fit, se, missing = force.fit, force.se, force.missing
    out: list[Estimate] = []
    c = base.controller
    if fit is None:
        out.append(
            Estimate("bar mass (force balance)", None, c.bar_mass, None, None, "kg", missing)
        )
        out.append(Estimate("bar mass (Theorem 5)", None, c.bar_mass, None, None, "kg", missing))
    else:
        out.append(
            Estimate(
                "bar mass (force balance)",
                None,
                c.bar_mass,
                fit.theta.m,
                fit.quantile * se["m"],
                "kg",
                "P&D (6) summed",
                fit.rms[0],
            )
        )
        t5 = [theorem5_bar_mass(d, fit) for d in flights]
        ok = [(r[0], r[1]) for r in t5 if not isinstance(r, str)]
        if ok:
            m5, se5 = pooled(ok)
            out.append(
                Estimate(
                    "bar mass (Theorem 5)",
                    None,
                    c.bar_mass,
                    m5,
                    fit.quantile * se5,
                    "kg",
                    "the integral's steady value",
                )
            )
        else:
            why = "; ".join(sorted({r for r in t5 if isinstance(r, str)}))
            out.append(Estimate("bar mass (Theorem 5)", None, c.bar_mass, None, None, "kg", why))
    return out


def _battery(force: _Force, flights: Sequence[FlightData], base: Config) -> list[Estimate]:
    """The thrust loss from the force model and from the integral's drift; the voltage's slope."""
    fit, se, missing = force.fit, force.se, force.missing
    out: list[Estimate] = []
    loss = base.sim.battery.thrust_loss_per_minute
    if fit is not None and "lam" in se:
        out.append(
            Estimate(
                "thrust loss (force model)",
                None,
                loss,
                fit.theta.lam,
                fit.quantile * se["lam"],
                "1/min",
            )
        )
    else:
        why = missing or f"needs >= {MIN_DRIFT_SPAN:.0f} s of flight"
        out.append(Estimate("thrust loss (force model)", None, loss, None, None, "1/min", why))
    drifts = [integral_drift(d, None if fit is None else fit.theta) for d in flights]
    ok_d = [x for x in drifts if not isinstance(x, str)]
    if ok_d:
        lam, se_l = pooled(ok_d)
        out.append(Estimate("thrust loss (integral drift)", None, loss, lam, Z95 * se_l, "1/min"))
    else:
        why = "; ".join(sorted({x for x in drifts if isinstance(x, str)}))
        out.append(Estimate("thrust loss (integral drift)", None, loss, None, None, "1/min", why))
    volts = [x for x in (voltage_slope(d) for d in flights) if x is not None]
    if volts:
        vs, vse = pooled(volts)
        out.append(
            Estimate(
                "battery voltage slope", None, None, vs, Z95 * vse, "V/min", "/link battery voltage"
            )
        )
    else:
        why = "no /link battery voltage in the logs (fly and sim --wire logs have it)"
        out.append(Estimate("battery voltage slope", None, None, None, None, "V/min", why))
    return out


def _mocap(flights: Sequence[FlightData], base: Config) -> list[Estimate]:
    """The mocap's latency and noise."""
    out: list[Estimate] = []
    mo = [mocap_figures(d) for d in flights]
    sm = base.sim.mocap
    out.append(
        Estimate(
            "mocap latency",
            None,
            sm.latency,
            float(np.median([m[0] for m in mo])),
            max(m[1] for m in mo) / 2,
            "s",
            "receive - capture, 95 % spread",
        )
    )
    out.append(
        Estimate(
            "mocap position noise",
            None,
            sm.position_noise,
            float(np.mean([m[2] for m in mo])),
            None,
            "m",
            "about the smoothed poses",
        )
    )
    out.append(
        Estimate(
            "mocap angle noise",
            None,
            sm.angle_noise,
            float(np.mean([m[3] for m in mo])),
            None,
            "rad",
            "vehicle axes",
        )
    )
    return out


def _attitude(flights: Sequence[FlightData], base: Config) -> list[Estimate]:
    """The attitude loop achieved: the steady lean gain and k_theta of (36)."""
    out: list[Estimate] = []
    att = [attitude_loop(d) for d in flights]
    ok_a = [a for a in att if not isinstance(a, str)]
    if ok_a:
        gain, se_g = pooled([(a[0], a[1]) for a in ok_a])
        kt, se_k = pooled([(a[2], a[3]) for a in ok_a])
        out.append(
            Estimate(
                "lean gain (steady)", None, 1.0, gain, Z95 * se_g, "", "measured / commanded tilt"
            )
        )
        out.append(
            Estimate(
                "attitude gain k_theta",
                None,
                base.system.attitude_gain,
                kt,
                Z95 * se_k,
                "1/s",
                "(36), system.attitude_gain (not patched)",
            )
        )
    else:
        why = "; ".join(sorted({a for a in att if isinstance(a, str)}))
        out.append(Estimate("lean gain (steady)", None, 1.0, None, None, "", why))
        out.append(
            Estimate(
                "attitude gain k_theta", None, base.system.attitude_gain, None, None, "1/s", why
            )
        )
    return out


def format_identification(ident: Identification) -> str:
    """The table: config value, estimate, 95 % interval, change, residual or what is missing."""
    lines = [
        f"identify: {len(ident.logs)} log(s): " + ", ".join(ident.logs),
        f"{'quantity':30s} {'config':>10s} {'estimate':>10s} {'95% +-':>9s} {'change':>8s}  note",
    ]

    def num(x: float | None) -> str:
        return "-" if x is None else f"{x:10.4g}"

    for e in ident.estimates:
        change = ""
        if e.value is not None and e.config not in (None, 0.0):
            change = f"{100 * (e.value - e.config) / abs(e.config):+7.1f}%"
        note = e.note
        if e.residual is not None:
            note = (note + "; " if note else "") + f"residual rms {e.residual:.3g}"
        unit = f" {e.unit}" if e.unit else ""
        lines.append(
            f"{e.name + unit:30s} {num(e.config):>10s} {num(e.value):>10s} "
            f"{(f'{e.interval:9.2g}' if e.interval is not None else '-'):>9s} {change:>8s}  {note}"
        )
    ov = patch_overrides(ident)
    lines.append("patch: " + (" ".join(f"--set {o}" for o in ov) if ov else "nothing identified"))
    return "\n".join(lines)
