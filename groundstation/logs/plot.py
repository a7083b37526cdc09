"""`groundstation plot LOG [LOG ...] [--out F.png]`: the paper-style figure a log calls for.

A log of the PID law gets the P&D Fig. 2 style figure (`plot_log`): bar position with the
set-point, vehicle positions, RC PWM commands, bar pitch theta and yaw psi (n = (cos th cos
psi, cos th sin psi, sin th)), cable angles from vertical, integral states xi_i of (42)-(43).
A log with ``/tognon`` (the elastic plant under Tognon et al.'s admittance law) gets the T
Fig. 6 style figure: position and attitude errors over time, the storage function V of (18),
the internal force with its set t_L, the cable tensions and the load's pitch and yaw; several
such logs overlay in one figure, one colour per log (per initial condition, as Fig. 6;
`plot_logs`).

Every panel marks the mission's phases (``/events`` named "mission"; without them the
targets and disturbances of ``/mission`` or of the config's mission file) and the
supervisor's transitions (``/events`` named hold, descend, land, killed, fly). Time is log
time, s. matplotlib (the ``plot`` extra) is imported only here, with the Agg backend.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from groundstation.extras import import_extra
from groundstation.logs.marks import Mark, draw_marks, format_vector, log_marks
from groundstation.logs.read import LogError, read_config
from mocap.mcap_source import iter_raw

__all__ = [
    "LogSeries",
    "TognonSeries",
    "has_tognon",
    "load_series",
    "load_tognon",
    "pd_figure",
    "pd_overlay_figure",
    "plot_log",
    "plot_logs",
    "tognon_figure",
]

_VEHICLES = ("uav1", "uav2")
_FIGSIZE = (13, 10)  # in, at 100 dpi: 1300 x 1000 px
_DPI = 100

_PWM_MEAN = 0.5  # s: the window of the RC panel's running mean


@dataclass(frozen=True)
class LogSeries:
    """The time series a P&D plot needs, from ``/control/state``, ``/rc/*`` and ``/events``.

    t: (N,) s. bar_p, bar_p_set: (N, 3) m. uav_p: (N, 2, 3) m. pitch, yaw, yaw_set: (N,) rad.
    cable_angle: (N, 2) rad from vertical. integral: (N, 2) xi_i. rc_t[v]: (M,) s and rc[v]:
    (M, 18) us per vehicle. events: (t s, level, name, message). marks: what `log_marks`
    finds. NaN where not finite.
    """

    t: np.ndarray
    bar_p: np.ndarray
    bar_p_set: np.ndarray
    uav_p: np.ndarray
    pitch: np.ndarray
    yaw: np.ndarray
    yaw_set: np.ndarray
    cable_angle: np.ndarray
    integral: np.ndarray
    rc_t: dict[str, np.ndarray] = field(default_factory=dict)
    rc: dict[str, np.ndarray] = field(default_factory=dict)
    events: tuple[tuple[float, int, str, str], ...] = ()
    marks: tuple[Mark, ...] = ()


@dataclass(frozen=True)
class TognonSeries:
    """The T Fig. 6 series of one log, from ``/tognon`` (plant truth).

    t: (N,) s. position_error: (N,) m, |p_L - p_L*|. attitude_error: (N,) rad, |pitch error| +
    |yaw error|. storage: (N,) J, V of (18) (NaN without the admittance law).
    internal_force, internal_force_set: (N,) N. tensions: (N, 2) N. pitch, yaw, pitch_set,
    yaw_set: (N,) rad (T's ZYX angles). label: the log's name and initial condition.
    internal_force_law: the config's t_L (N) or None. marks: as `log_marks`.
    """

    t: np.ndarray
    position_error: np.ndarray
    attitude_error: np.ndarray
    storage: np.ndarray
    internal_force: np.ndarray
    internal_force_set: np.ndarray
    tensions: np.ndarray
    pitch: np.ndarray
    yaw: np.ndarray
    pitch_set: np.ndarray
    yaw_set: np.ndarray
    label: str = ""
    internal_force_law: float | None = None
    marks: tuple[Mark, ...] = ()


def _xyz(v: dict) -> tuple:
    return (v["x"], v["y"], v["z"])


def _num(v: Any) -> float:
    return float("nan") if v is None else float(v)


def load_series(path: Path | str) -> LogSeries:
    """Read the P&D plot's series of a log (finished or recovered)."""
    if not Path(path).is_file():
        raise LogError(f"log not found: {path}")
    topics = ["/config", "/mission", "/control/state", "/events", *(f"/rc/{v}" for v in _VEHICLES)]
    rows: list[tuple] = []
    rc: dict[str, list] = {v: [] for v in _VEHICLES}
    rc_t: dict[str, list] = {v: [] for v in _VEHICLES}
    events = []
    header: dict[str, dict] = {}
    for m in iter_raw(path, topics):
        msg = json.loads(m.data)
        t = m.log_time * 1e-9
        if m.topic == "/control/state":
            bar, sp = msg["bar"], msg["setpoint"]
            u1, u2 = msg["uav1"], msg["uav2"]
            rows.append(
                (t, *_xyz(bar["position"]), *_xyz(sp["position"]), *_xyz(u1["position"]),
                 *_xyz(u2["position"]), bar["pitch"], bar["yaw"], sp["yaw"],
                 u1["cable_angle"], u2["cable_angle"], u1["integral"], u2["integral"])
            )  # fmt: skip
        elif m.topic == "/events":
            events.append((t, msg["level"], msg["name"], msg["message"]))
        elif m.topic in ("/config", "/mission"):
            header.setdefault(m.topic, msg)
        else:
            vehicle = m.topic.rsplit("/", 1)[1]
            rc_t[vehicle].append(t)
            rc[vehicle].append(msg["channels"])
    if not rows:
        raise LogError(f"{path}: no /control/state messages to plot")
    a = np.array(rows, dtype=float)
    return LogSeries(
        t=a[:, 0],
        bar_p=a[:, 1:4],
        bar_p_set=a[:, 4:7],
        uav_p=a[:, 7:13].reshape(-1, 2, 3),
        pitch=a[:, 13],
        yaw=a[:, 14],
        yaw_set=a[:, 15],
        cable_angle=a[:, 16:18],
        integral=a[:, 18:20],
        rc_t={v: np.array(rc_t[v], dtype=float) for v in _VEHICLES},
        rc={v: np.array(rc[v], dtype=float).reshape(-1, 18) for v in _VEHICLES},
        events=tuple(events),
        marks=log_marks(events, header.get("/mission"), header.get("/config")),
    )


def has_tognon(path: Path | str) -> bool:
    """True if the log carries ``/tognon`` messages (an elastic-plant simulation)."""
    if not Path(path).is_file():
        raise LogError(f"log not found: {path}")
    return next(iter_raw(path, ["/tognon"]), None) is not None


def _initial_label(config: Mapping | None) -> str:
    """The start of an elastic simulation, from its config: "p0 (x, y, z) m θ0 .. ψ0 ..",
    with t_L."""
    if not config:
        return ""
    parts = []
    initial = (config.get("sim", {}).get("elastic") or {}).get("initial") or {}
    if initial.get("position") is not None:
        parts.append(f"p0={format_vector(initial['position'])} m")
    if initial.get("euler_zyx") is not None:
        _, pitch, yaw = initial["euler_zyx"]
        parts.append(f"θ0={math.degrees(pitch):.0f}° ψ0={math.degrees(yaw):.0f}°")
    t_l = (config.get("controller", {}).get("admittance") or {}).get("internal_force")
    if t_l is not None:
        parts.append(f"t_L={t_l:g} N")
    return " ".join(parts)


def load_tognon(path: Path | str) -> TognonSeries:
    """Read the ``/tognon`` series of a log (finished or recovered)."""
    if not Path(path).is_file():
        raise LogError(f"log not found: {path}")
    rows: list[tuple] = []
    events = []
    header: dict[str, dict] = {}
    for m in iter_raw(path, ["/config", "/mission", "/events", "/tognon"]):
        msg = json.loads(m.data)
        t = m.log_time * 1e-9
        if m.topic == "/tognon":
            load, sp = msg["load"], msg["setpoint"]
            tensions = msg.get("tensions") or (None, None)
            rows.append(
                (t, _num(msg["position_error"]), _num(msg["attitude_error"]),
                 _num(msg.get("storage")), _num(msg.get("internal_force")),
                 _num(msg.get("internal_force_set")), _num(tensions[0]), _num(tensions[1]),
                 _num(load["pitch"]), _num(load["yaw"]), _num(sp["pitch"]), _num(sp["yaw"]))
            )  # fmt: skip
        elif m.topic == "/events":
            events.append((t, msg["level"], msg["name"], msg["message"]))
        else:
            header.setdefault(m.topic, msg)
    if not rows:
        raise LogError(f"{path}: no /tognon messages to plot")
    a = np.array(rows, dtype=float)
    config = header.get("/config")
    t_l = None
    if config:
        t_l = (config.get("controller", {}).get("admittance") or {}).get("internal_force")
    initial = _initial_label(config)
    return TognonSeries(
        t=a[:, 0],
        position_error=a[:, 1],
        attitude_error=a[:, 2],
        storage=a[:, 3],
        internal_force=a[:, 4],
        internal_force_set=a[:, 5],
        tensions=a[:, 6:8],
        pitch=a[:, 8],
        yaw=a[:, 9],
        pitch_set=a[:, 10],
        yaw_set=a[:, 11],
        label=f"{Path(path).name}: {initial}" if initial else Path(path).name,
        internal_force_law=None if t_l is None else float(t_l),
        marks=log_marks(events, header.get("/mission"), config),
    )


def _channel_labels(path: Path | str) -> dict[int, str]:
    """0-based RC channel index -> axis name, from the log's config (default ch1-ch4)."""
    labels = {i: f"ch{i + 1}" for i in range(4)}
    try:
        rc = read_config(path)["vehicles"][0]["rc"]
        for axis in ("roll", "pitch", "throttle", "yaw"):
            labels[int(rc[axis]["channel"]) - 1] = axis
    except (LogError, KeyError, IndexError, TypeError, ValueError):
        pass
    return labels


def _running_mean(t: np.ndarray, y: np.ndarray, window: float) -> np.ndarray:
    """The mean of `y` over the last `window` s at each sample (NaN samples skipped)."""
    ok = np.isfinite(y)
    csum = np.concatenate(([0.0], np.cumsum(np.where(ok, y, 0.0))))
    cnum = np.concatenate(([0], np.cumsum(ok)))
    start = np.searchsorted(t, t - window, side="right")
    stop = np.arange(1, len(t) + 1)
    n = cnum[stop] - cnum[start]
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(n > 0, (csum[stop] - csum[start]) / n, np.nan)


def _unwrap(a: np.ndarray) -> np.ndarray:
    out = a.copy()
    ok = np.isfinite(a)
    out[ok] = np.unwrap(a[ok])
    return out


def _pyplot() -> Any:
    matplotlib = import_extra("matplotlib", "plot", "groundstation plot")
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig: Any, out: Path) -> Path:
    import matplotlib.pyplot as plt

    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(out, dpi=_DPI)
    finally:
        plt.close(fig)
    return out


def pd_figure(path: Path | str) -> Any:
    """The P&D Fig. 2 style figure of one log (a matplotlib Figure, 3 x 2 panels: (a) bar
    position, (b) vehicle positions, (c) RC commands, (d) bar attitude, (e) cable angles, (f)
    integral states); close it with ``matplotlib.pyplot.close``."""
    plt = _pyplot()
    s = load_series(path)
    fig, axes = plt.subplots(3, 2, figsize=_FIGSIZE, sharex=True, layout="constrained")
    fig.get_layout_engine().set(h_pad=0.06)
    (ax_bar, ax_uav), (ax_pwm, ax_att), (ax_cab, ax_int) = axes
    colors = ("tab:red", "tab:green", "tab:blue")
    for j, c in enumerate("xyz"):
        ax_bar.plot(s.t, s.bar_p[:, j], color=colors[j], label=c)
        ax_bar.plot(s.t, s.bar_p_set[:, j], color="k", ls="--", lw=0.7,
                    label="set-point p*" if j == 0 else None)  # fmt: skip
        for i, ls in enumerate(("-", "--")):
            label = f"{c} ({_VEHICLES[i]})"
            ax_uav.plot(s.t, s.uav_p[:, i, j], color=colors[j], ls=ls, label=label)
    ax_bar.set(title="(a) bar position p", ylabel="position (m, world)")
    ax_uav.set(title="(b) vehicle positions", ylabel="position (m, world)")
    labels = _channel_labels(path)
    for v, ls in zip(_VEHICLES, ("-", "--"), strict=True):
        pwm = s.rc[v].copy()
        pwm[(pwm < 800) | (pwm > 2200)] = np.nan  # 0 / 65535 / 65534: not a PWM
        for ch, name in sorted(labels.items()):
            ax_pwm.plot(s.rc_t[v], pwm[:, ch], ls="-", lw=0.4, alpha=0.25, color=f"C{ch}")
            ax_pwm.plot(s.rc_t[v], _running_mean(s.rc_t[v], pwm[:, ch], _PWM_MEAN), ls=ls,
                        lw=1.2, color=f"C{ch}", label=f"{name} ({v})")  # fmt: skip
    ax_pwm.set(title=f"(c) RC commands sent (faint: raw, bold: {_PWM_MEAN:g} s mean)",
               ylabel="PWM (µs)")  # fmt: skip
    ax_att.plot(s.t, np.degrees(s.pitch), label="pitch θ")
    ax_att.plot(s.t, np.degrees(_unwrap(s.yaw)), label="yaw ψ")
    ax_att.plot(s.t, np.degrees(_unwrap(s.yaw_set)), ls="--", color="k", lw=0.7, label="ψ*")
    ax_att.set(title="(d) bar attitude, n = (cθ cψ, cθ sψ, sθ)", ylabel="angle (deg)")
    for i in range(2):
        ax_cab.plot(s.t, np.degrees(s.cable_angle[:, i]), lw=0.8, label=f"cable {i + 1}")
        ax_int.plot(s.t, s.integral[:, i], label=f"ξ{i + 1} ({_VEHICLES[i]})")
    ax_cab.set(title="(e) cable angles from vertical", ylabel="angle (deg)")
    ax_int.set(title="(f) integral states ξ_i of (42)-(43)", ylabel="ξ (m s)")
    for ax in axes.flat:
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize=7, ncols=2 if ax in (ax_uav, ax_pwm) else 1)
    draw_marks(fig, axes.flat, axes[0], s.marks, (s.t[0], s.t[-1]))
    for ax in axes[-1]:
        ax.set_xlabel("t (s, log time)")
    fig.suptitle(f"{Path(path).name}: P&D Fig. 2 style")
    return fig


def tognon_figure(paths: Sequence[Path | str]) -> Any:
    """The T Fig. 6 style figure of ``/tognon`` logs, one colour per log (a matplotlib Figure,
    3 x 2 panels: position error, attitude error, storage V, internal force with its set,
    cable tensions, load pitch and yaw); close it with ``matplotlib.pyplot.close``."""
    plt = _pyplot()
    series = [load_tognon(p) for p in paths]
    fig, axes = plt.subplots(3, 2, figsize=_FIGSIZE, sharex=True, layout="constrained")
    fig.get_layout_engine().set(h_pad=0.06)
    (ax_pos, ax_att), (ax_v, ax_int), (ax_ten, ax_ang) = axes
    for k, s in enumerate(series):
        c = f"C{k}"
        ax_pos.plot(s.t, s.position_error, color=c, label=s.label)
        ax_att.plot(s.t, np.degrees(s.attitude_error), color=c)
        if np.isfinite(s.storage).any():
            ax_v.plot(s.t, s.storage, color=c)
        ax_int.plot(s.t, s.internal_force, color=c)
        ax_int.plot(s.t, s.internal_force_set, color=c, ls="--", lw=1.0)
        ax_ten.plot(s.t, s.tensions[:, 0], color=c, lw=1.0)
        ax_ten.plot(s.t, s.tensions[:, 1], color=c, ls="--", lw=1.0)
        ax_ang.plot(s.t, np.degrees(s.pitch), color=c, lw=1.0)
        ax_ang.plot(s.t, np.degrees(_unwrap(s.yaw)), color=c, ls="--", lw=1.0)
    first = series[0]
    ax_ang.plot(first.t, np.degrees(first.pitch_set), color="k", ls=":", lw=0.9)
    ax_ang.plot(first.t, np.degrees(_unwrap(first.yaw_set)), color="k", ls=":", lw=0.9)
    ax_pos.set(title="position error |p_L − p̄_L|", ylabel="error (m)")
    ax_att.set(title="attitude error |θ − θ̄| + |ψ − ψ̄|", ylabel="error (deg)")
    ax_v.set(title="storage function V of (18)", ylabel="V (J)")
    if not any(np.isfinite(s.storage).any() for s in series):
        ax_v.text(0.5, 0.5, "no V: not the admittance law", transform=ax_v.transAxes,
                  ha="center", va="center", color="0.4")  # fmt: skip
    elif all(np.nanmin(s.storage) > 0.0 for s in series if np.isfinite(s.storage).any()):
        ax_v.set_yscale("log")
    ax_int.set(title="internal force ½(f₁ − f₂)ᵀ R_L e₁ (dashed: set t_L)", ylabel="force (N)")
    ax_ten.set(title="cable tensions |f_i| (solid: cable 1, dashed: cable 2)",
               ylabel="tension (N)")  # fmt: skip
    ax_ang.set(title="load pitch θ (solid), yaw ψ (dashed); dotted: set-point",
               ylabel="angle (deg)")  # fmt: skip
    for ax in axes.flat:
        ax.grid(True, alpha=0.3)
    ax_pos.legend(loc="best", fontsize=7, title="log: initial condition",
                  title_fontsize=7)  # fmt: skip
    marks = sorted({mk for s in series for mk in s.marks}, key=lambda m: m.t)
    span = (min(s.t[0] for s in series), max(s.t[-1] for s in series))
    draw_marks(fig, axes.flat, axes[0], marks, span)
    for ax in axes[-1]:
        ax.set_xlabel("t (s, log time)")
    laws = sorted({s.internal_force_law for s in series if s.internal_force_law is not None})
    t_l = f", t_L = {', '.join(f'{x:g}' for x in laws)} N" if laws else ""
    names = Path(paths[0]).name if len(paths) == 1 else f"{len(paths)} logs"
    fig.suptitle(f"{names}: Tognon et al. Fig. 6 style (load truth{t_l})")
    return fig


def plot_log(path: Path | str, out_png: Path | str | None = None) -> Path:
    """Draw the log at `path` to `out_png` (default: beside the log, ``.png``); the path.

    The figure follows the content: T Fig. 6 style if the log has ``/tognon``, else P&D Fig. 2
    style (from ``/control/state``).
    """
    out = Path(out_png) if out_png is not None else Path(path).with_suffix(".png")
    return _save(tognon_figure([path]) if has_tognon(path) else pd_figure(path), out)


def plot_logs(paths: Sequence[Path | str], out_png: Path | str | None = None) -> Path:
    """Draw one log as `plot_log`, or several overlaid, one colour each: ``/tognon`` logs as
    T Fig. 6's initial conditions, P&D logs with `pd_overlay_figure`, to `out_png`
    (default: beside the first log); the path."""
    if not paths:
        raise LogError("no log to plot")
    if len(paths) == 1:
        return plot_log(paths[0], out_png)
    plain = [str(p) for p in paths if not has_tognon(p)]
    out = Path(out_png) if out_png is not None else Path(paths[0]).with_suffix(".png")
    if len(plain) == len(paths):
        return _save(pd_overlay_figure(paths), out)
    if plain:
        raise LogError(
            f"only logs with /tognon overlay with each other; plot apart: {', '.join(plain)}"
        )
    return _save(tognon_figure(paths), out)


def _gains_label(path: Path | str) -> str:
    """The log's name and its yaw damping gain k_psi (beyond P&D) from its config."""
    try:
        k = float(read_config(path)["controller"]["gains"].get("k_psi", 0.0))
    except (LogError, KeyError, TypeError, ValueError, AttributeError):
        return Path(path).name
    return f"{Path(path).name} (k_psi = {k:g} 1/s)"


def pd_overlay_figure(paths: Sequence[Path | str]) -> Any:
    """Several P&D logs overlaid, one colour per log (e.g. the paper's law with and without
    the bar-yaw damping, docs/control.md): 2 x 2 panels, (a) bar yaw error psi - psi*, (b)
    bar position error |p - p*|, (c) the larger cable angle from vertical, (d) uav1's RC
    roll and pitch commands; close it with ``matplotlib.pyplot.close``."""
    plt = _pyplot()
    series = [load_series(p) for p in paths]
    fig, axes = plt.subplots(2, 2, figsize=_FIGSIZE, sharex=True, layout="constrained")
    (ax_yaw, ax_pos), (ax_cab, ax_pwm) = axes
    for k, (path, s) in enumerate(zip(paths, series, strict=True)):
        c = f"C{k}"
        err = np.angle(np.exp(1j * (s.yaw - s.yaw_set)))
        ax_yaw.plot(s.t, np.degrees(err), color=c, lw=0.8, label=_gains_label(path))
        ax_pos.plot(s.t, 100 * np.linalg.norm(s.bar_p - s.bar_p_set, axis=1), color=c, lw=0.8)
        ax_cab.plot(s.t, np.degrees(np.nanmax(s.cable_angle, axis=1)), color=c, lw=0.8)
        labels = {v: ch for ch, v in _channel_labels(path).items()}
        for axis, ls in (("roll", "-"), ("pitch", "--")):
            pwm = s.rc["uav1"][:, labels.get(axis, 0)].copy()
            pwm[(pwm < 800) | (pwm > 2200)] = np.nan
            ax_pwm.plot(s.rc_t["uav1"], pwm, color=c, ls=ls, lw=0.5, alpha=0.7,
                        label=f"{axis} (log {k + 1})")  # fmt: skip
    ax_yaw.set(title="(a) bar yaw error ψ − ψ*", ylabel="angle (deg)")
    ax_pos.set(title="(b) bar position error |p − p*|", ylabel="error (cm)")
    ax_cab.set(title="(c) larger cable angle from vertical", ylabel="angle (deg)")
    ax_pwm.set(title="(d) uav1 RC roll (solid), pitch (dashed)", ylabel="PWM (µs)")
    for ax in axes.flat:
        ax.grid(True, alpha=0.3)
    ax_yaw.legend(loc="best", fontsize=7)
    ax_pwm.legend(loc="best", fontsize=7, ncols=2)
    span = (min(s.t[0] for s in series), max(s.t[-1] for s in series))
    draw_marks(fig, axes.flat, axes[0], series[0].marks, span)
    for ax in axes[-1]:
        ax.set_xlabel("t (s, log time)")
    fig.suptitle(f"{len(paths)} logs overlaid: P&D law")
    return fig
