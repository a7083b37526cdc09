"""The pre-flight check on the previous flight: how far its integral settled from where it
started (a model that is off), from the newest ``fly-*.mcap`` of the log folder.
"""

from __future__ import annotations

import contextlib
from pathlib import Path

import numpy as np
from mcap.exceptions import McapError

from groundstation.analysis.identification.flight_data import load_flight
from groundstation.analysis.identification.integral import settle_time, settled_still
from groundstation.config import Config
from groundstation.control.pid_law import (
    PidGains,
    PidLaw,
    PidSaturation,
    sat,
)
from groundstation.logs.read import LogError
from groundstation.pipeline import law_model

__all__ = ["integral_settling", "previous_flight_log", "previous_integral_warning"]


def integral_settling(
    path: Path | str, reference: Config | None = None
) -> tuple[float, float, float] | None:
    """(start, settled, sigma_iz) of a log's integral as forces sigma(k_iz xi), m/s^2: the
    median over its first settled still set-point window, against its start: the
    warm start's steady_integral(integral_init_bar_mass) of the log's config, or, when that
    is null (fly builds the integral from 0 on the floor), of `reference`'s, else the first
    logged xi. The vehicle with the larger difference. None when the log has no integral."""
    d = load_flight(path)
    c = d.config.controller
    if c.type != "pid" or c.gains.ki_z <= 0.0 or not np.isfinite(d.xi).any():
        return None
    xi_typ = np.nanmedian(d.xi[:, d.still]) if d.still.any() else 0.0
    ok = settled_still(d, settle_time(d.config, c.gains.ki_z * float(np.nan_to_num(xi_typ))))
    if not ok.any():
        return None
    edges = np.flatnonzero(np.diff(np.concatenate([[0], ok.astype(int), [0]])))
    settled = np.median(d.xi[:, edges[0] : edges[1]], axis=1)  # the first: least battery drain
    start = d.xi[:, np.flatnonzero(np.all(np.isfinite(d.xi), axis=0))[0]]
    init = c.integral_init_bar_mass
    if init is None and reference is not None:
        init = reference.controller.integral_init_bar_mass
    if init is not None:
        law = PidLaw(
            PidGains(c.gains.kp, c.gains.kd, c.gains.ki_z),
            PidSaturation(c.saturation.p, c.saturation.d, c.saturation.i_z),
            law_model(d.config),
            windup_fraction=c.windup_fraction,
        )
        with contextlib.suppress(ValueError):  # beyond the integral's authority: as logged
            start = law.steady_integral(init)
    fs = np.asarray(sat(c.gains.ki_z * np.asarray(start), c.saturation.i_z))
    fe = np.asarray(sat(c.gains.ki_z * settled, c.saturation.i_z))
    k = int(np.argmax(np.abs(fe - fs)))
    return float(fs[k]), float(fe[k]), float(c.saturation.i_z)


def previous_integral_warning(config: Config) -> tuple[bool, str]:
    """The pre-flight check on the previous flight (the newest fly-*.mcap in
    recorder.directory): (warn, detail); warn when its integral settled more than
    supervisor.integral_warning sigma_iz from its start."""
    log = previous_flight_log(config.recorder.directory)
    if log is None:
        return False, "no previous flight log"
    try:
        got = integral_settling(log, config)
    except (LogError, McapError, ValueError, KeyError, IndexError, TypeError, OSError) as exc:
        return False, f"{log.name}: not readable ({exc})"  # an old or torn log: no verdict
    if got is None:
        return False, f"{log.name}: no settled integral"
    start, settled, bound = got
    frac = abs(settled - start) / bound
    limit = config.supervisor.integral_warning
    detail = (
        f"{log.name}: sigma(k_iz xi) settled at {settled:.2f} m/s^2 from {start:.2f} "
        f"({100 * frac:.0f}% of sigma_iz, limit {100 * limit:.0f}%)"
    )
    if frac > limit:
        detail += ": the model is off, run groundstation identify on it"
    return frac > limit, detail


def previous_flight_log(directory: Path | str) -> Path | None:
    """The newest ``fly-*.mcap`` in `directory` (None if there is none)."""
    logs = sorted(Path(directory).glob("fly-*.mcap"), key=lambda p: p.stat().st_mtime)
    return logs[-1] if logs else None
