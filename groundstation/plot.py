"""`groundstation plot LOG [--out F.png]`: one figure in the style of P&D Fig. 2.

Panels (time in s, log time): bar position with the set-point, vehicle positions, RC PWM
commands, bar pitch theta and yaw psi (n = (cos th cos psi, cos th sin psi, sin th)), cable
angles from vertical, integral states xi_i of (42)-(43). Mission phases (``/events`` named
"mission") are dotted grey lines, every other event a red dashed line. matplotlib (the
``plot`` extra) is imported only here, with the Agg backend.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from groundstation.logread import LogError, read_config
from groundstation.recorder import PHASE_EVENT_NAME
from mocap.replay import iter_raw

__all__ = ["LogSeries", "load_series", "plot_log"]

_VEHICLES = ("uav1", "uav2")


@dataclass(frozen=True)
class LogSeries:
    """The time series a plot needs, from ``/control/state``, ``/rc/*`` and ``/events``.

    t: (N,) s. bar_p, bar_p_set: (N, 3) m. uav_p: (N, 2, 3) m. pitch, yaw, yaw_set: (N,) rad.
    cable_angle: (N, 2) rad from vertical. integral: (N, 2) xi_i. rc_t[v]: (M,) s and rc[v]:
    (M, 18) us per vehicle. events: (t s, level, name, message). NaN where not finite.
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


def _xyz(v: dict) -> tuple:
    return (v["x"], v["y"], v["z"])


def load_series(path: Path | str) -> LogSeries:
    """Read the plotted series of a log (finished or recovered)."""
    if not Path(path).is_file():
        raise LogError(f"log not found: {path}")
    topics = ["/control/state", "/events", *(f"/rc/{v}" for v in _VEHICLES)]
    rows: list[tuple] = []
    rc: dict[str, list] = {v: [] for v in _VEHICLES}
    rc_t: dict[str, list] = {v: [] for v in _VEHICLES}
    events = []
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


def _unwrap(a: np.ndarray) -> np.ndarray:
    out = a.copy()
    ok = np.isfinite(a)
    out[ok] = np.unwrap(a[ok])
    return out


def plot_log(path: Path | str, out_png: Path | str | None = None) -> Path:
    """Draw the log at `path` to `out_png` (default: beside the log, ``.png``); the path."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        raise LogError(
            "groundstation plot needs matplotlib: pip install 'bar-groundstation[plot]'"
        ) from None
    s = load_series(path)
    out = Path(out_png) if out_png is not None else Path(path).with_suffix(".png")
    fig, axes = plt.subplots(3, 2, figsize=(13, 10), sharex=True, constrained_layout=True)
    (ax_bar, ax_uav), (ax_pwm, ax_att), (ax_cab, ax_int) = axes
    colors = ("tab:red", "tab:green", "tab:blue")
    for j, c in enumerate("xyz"):
        ax_bar.plot(s.t, s.bar_p[:, j], color=colors[j], label=c)
        ax_bar.plot(s.t, s.bar_p_set[:, j], color=colors[j], ls="--", lw=0.8)
        for i, ls in enumerate(("-", "--")):
            label = c if i == 0 else None
            ax_uav.plot(s.t, s.uav_p[:, i, j], color=colors[j], ls=ls, label=label)
    ax_bar.set(title="bar position p (dashed: p*)", ylabel="m")
    ax_uav.set(title="vehicle positions (solid uav1, dashed uav2)", ylabel="m")
    labels = _channel_labels(path)
    for i, (v, ls) in enumerate(zip(_VEHICLES, ("-", "--"), strict=True)):
        pwm = s.rc[v].copy()
        pwm[(pwm < 800) | (pwm > 2200)] = np.nan  # 0 / 65535 / 65534: not a PWM
        for ch, name in sorted(labels.items()):
            ax_pwm.plot(
                s.rc_t[v], pwm[:, ch], ls=ls, color=f"C{ch}", label=name if i == 0 else None
            )
    ax_pwm.set(title="RC commands (solid uav1, dashed uav2)", ylabel="PWM (us)")
    ax_att.plot(s.t, np.degrees(s.pitch), label="pitch θ")
    ax_att.plot(s.t, np.degrees(_unwrap(s.yaw)), label="yaw ψ")
    ax_att.plot(
        s.t, np.degrees(_unwrap(s.yaw_set)), ls="--", color="tab:orange", lw=0.8, label="ψ*"
    )
    ax_att.set(title="bar attitude n = (cθ cψ, cθ sψ, sθ)", ylabel="deg")
    for i in range(2):
        ax_cab.plot(s.t, np.degrees(s.cable_angle[:, i]), label=f"cable {i + 1}")
        ax_int.plot(s.t, s.integral[:, i], label=f"ξ{i + 1}")
    ax_cab.set(title="cable angles from vertical", ylabel="deg")
    ax_int.set(title="integral states ξ_i (42)-(43)", ylabel="m s")
    for ax in axes.flat:
        for t, _level, name, _message in s.events:
            phase = name == PHASE_EVENT_NAME
            ax.axvline(t, color="0.5" if phase else "tab:red", ls=":" if phase else "--", lw=0.8)
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize=7)
    for ax in axes[0]:
        for t, _level, name, message in s.events:
            ax.annotate(message[:30], (t, 1.0), xycoords=("data", "axes fraction"), rotation=90,
                        va="top", ha="right", fontsize=6,
                        color="0.4" if name == PHASE_EVENT_NAME else "tab:red")  # fmt: skip
    for ax in axes[-1]:
        ax.set_xlabel("t (s)")
    fig.suptitle(f"{Path(path).name}")
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return out
