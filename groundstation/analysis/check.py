"""`groundstation check`: the gain certificate as a table or JSON, and the refusal of
`sim` / `fly` for gains that fail it (docs/stability.md).

Exit status of `run_check`: 0 every condition passes, 1 some fail (2, a bad config, is the
CLI's).
"""

from __future__ import annotations

import json as _json
import math
from typing import TYPE_CHECKING

from groundstation.analysis.certificate.inputs import CertInputs, inputs_from_config
from groundstation.analysis.certificate.results import Certificate, Condition, Mode
from groundstation.analysis.certificate.yaw_damping import YawSuggestion, suggest_k_psi
from groundstation.analysis.stability import certify

if TYPE_CHECKING:  # pragma: no cover
    from groundstation.config import Config, Mission

__all__ = [
    "certificate_json",
    "format_certificate",
    "refusal_for_config",
    "refusal_message",
    "run_check",
    "suggestion_report",
]


def _inputs(obj: CertInputs | Config, mission: Mission | None = None) -> CertInputs:
    if isinstance(obj, CertInputs):
        return obj
    if mission is None:
        from groundstation.config import load_mission

        try:
            mission = load_mission(obj.mission_path())
        except (OSError, ValueError):
            mission = None
    return inputs_from_config(obj, mission)


def _num(x: float) -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "-"
    if math.isinf(x):
        return "inf"
    return f"{x:.4g}"


def _margin(c: Condition) -> str:
    return "-" if c.margin is None else ("inf" if math.isinf(c.margin) else f"{c.margin:.3g}x")


def _eig(lam: complex) -> str:
    if abs(lam.imag) < 1e-12:
        return f"{lam.real:.4g}"
    return f"{lam.real:.4g} ± {abs(lam.imag):.4g}j"


def _distinct_modes(modes: tuple[Mode, ...]) -> list[Mode]:
    """One line per real eigenvalue or conjugate pair, slowest first within each motion."""
    out = [md for md in modes if md.eigenvalue.imag >= 0.0]
    order = {"z": 0, "theta": 1, "x": 2, "delta": 3, "y": 4, "psi": 5}
    return sorted(out, key=lambda md: (order.get(md.motion, 9), -md.eigenvalue.real))


def format_certificate(inp: CertInputs, cert: Certificate) -> str:
    """The human-readable certificate: conditions table, slowest mode, every mode."""
    lines = [
        "Gain certificate (Pereira & Dimarogonas, with errata): "
        f"true bar m = {inp.true_bar_mass:g} kg, law bar m^ = {inp.law_bar_mass:g} kg, "
        f"k_theta = {inp.attitude_gain:g} 1/s",
        "",
    ]
    w = max(len(c.name) for c in cert.conditions) if cert.conditions else 20
    lines.append(f"{'condition':<{w}}  {'value':>10}  {'bound':>10}  {'margin':>8}  result")
    for c in cert.conditions:
        lines.append(
            f"{c.name:<{w}}  {_num(c.value):>10}  {_num(c.bound):>10}  {_margin(c):>8}  "
            f"{'PASS' if c.passed else 'FAIL'}"
        )
    lines.append("")
    if cert.slowest is not None:
        s = cert.slowest
        lines.append(
            f"slowest mode: {s.motion}, lambda = {_eig(s.eigenvalue)} 1/s, time constant "
            f"{s.time_constant:.3g} s, damping {s.damping:.3g}"
        )
        lines.append("")
        lines.append(f"{'motion':<7} {'eigenvalue 1/s':>22} {'tau s':>9} {'damping':>8}")
        for md in _distinct_modes(cert.modes):
            lines.append(
                f"{md.motion:<7} {_eig(md.eigenvalue):>22} {md.time_constant:>9.3g} "
                f"{md.damping:>8.3g}"
            )
        lines.append("")
    if cert.xi_star:
        lines.append(f"steady integral xi* = {', '.join(f'{x:.4f}' for x in cert.xi_star)} m s")
    lines += [f"note: {n}" for n in cert.notes]
    lines.append(
        "certificate: PASS"
        if cert.passed
        else "certificate: FAIL (" + "; ".join(c.name for c in cert.failed) + ")"
    )
    return "\n".join(lines)


def _finite(x: float | None) -> float | None:
    return None if x is None or not math.isfinite(x) else float(x)


def certificate_json(inp: CertInputs, cert: Certificate) -> dict:
    """The certificate as plain JSON data (non-finite numbers become null)."""

    def mode(md: Mode) -> dict:
        return {
            "motion": md.motion,
            "eigenvalue": [md.eigenvalue.real, md.eigenvalue.imag],
            "time_constant": _finite(md.time_constant),
            "damping": md.damping,
            "frequency": md.frequency,
        }

    return {
        "passed": cert.passed,
        "analytic": cert.analytic,
        "conditions": [
            {
                "name": c.name,
                "value": _finite(c.value),
                "bound": _finite(c.bound),
                "kind": c.kind,
                "margin": _finite(c.margin),
                "passed": c.passed,
                "detail": c.detail,
            }
            for c in cert.conditions
        ],
        "slowest": mode(cert.slowest) if cert.slowest is not None else None,
        "modes": [mode(md) for md in cert.modes],
        "xi_star": list(cert.xi_star),
        "notes": list(cert.notes),
        "inputs": {k: getattr(inp, k) for k in inp.__dataclass_fields__},
    }


def run_check(
    cert_inputs: CertInputs | Config, json: bool = False, mission: Mission | None = None
) -> tuple[str, int]:
    """Certify and report: (text, exit code 0 all pass / 1 some fail). `cert_inputs` is a
    `CertInputs` or a whole `Config` (then the set-point is its mission's first target)."""
    inp = _inputs(cert_inputs, mission)
    cert = certify(inp)
    text = (
        _json.dumps(certificate_json(inp, cert), indent=2)
        if json
        else format_certificate(inp, cert)
    )
    return text, 0 if cert.passed else 1


def refusal_message(cert: Certificate) -> str | None:
    """Why these gains must not fly (each failed condition with its value and bound), or
    None if the certificate passes."""
    if cert.passed:
        return None
    parts = []
    for c in cert.failed:
        rel = ">" if c.kind == "lower" else "<"
        parts.append(f"{c.name} fails: need {_num(c.value)} {rel} {_num(c.bound)}")
    return "gains not certified: " + "; ".join(parts)


def refusal_for_config(config: Config, mission: Mission | None = None) -> str | None:
    """`refusal_message` for a setup (what `groundstation sim` / `fly` call)."""
    return refusal_message(certify(_inputs(config, mission)))


def gains_refusal(config: Config) -> str | None:
    """Why the config's law must not fly, or None: the PID law's certificate
    (`refusal_for_config`), the admittance law's Theorem 3 at the mission's first target
    (`groundstation.analysis.tognon.admittance_check_report`)."""
    if config.controller.type == "admittance":
        from groundstation.analysis.tognon import admittance_check_report

        _, ok = admittance_check_report(config)
        return None if ok else "desired load pose not stable (Tognon et al., Theorem 3)"
    return refusal_for_config(config)


def format_suggestion(sug: YawSuggestion) -> str:
    """`check --suggest k_psi`'s lines: the suggested gain, its slowest mode against the
    paper's law, and the margin to the unstable end (numerical and, under Assumption 2,
    the Routh bound of `yaw_damping_interval`, groundstation/analysis/certificate/analytic.py)."""
    s, p = sug.slowest, sug.paper
    lo, hi = sug.plateau
    lines = [
        "suggest k_psi (bar-yaw damping beyond P&D; numerical linearisation, "
        f"{sug.evaluated} spectra):",
        f"  k_psi = 0: slowest mode {p.motion}, lambda = {_eig(p.eigenvalue)} 1/s, "
        f"time constant {p.time_constant:.3g} s",
        f"  slowest mode fastest for k_psi in [{lo:.3f}, {hi:.3f}] 1/s; suggested: the middle",
        f"  k_psi = {sug.k_psi:g} 1/s: slowest mode {s.motion}, lambda = {_eig(s.eigenvalue)} "
        f"1/s, time constant {s.time_constant:.3g} s, {sug.speedup:.2f}x faster",
    ]
    if sug.yaw is not None:
        lines.append(
            f"  slowest yaw (psi) mode there: {_eig(sug.yaw.eigenvalue)} 1/s, "
            f"time constant {sug.yaw.time_constant:.3g} s"
        )
    if sug.unstable_end is None:
        lines.append("  unstable end: none found")
    else:
        routh = (
            "" if sug.analytic_end is None else f" (Routh bound of A_psi: {sug.analytic_end:.4g})"
        )
        lines.append(
            f"  unstable end: k_psi = {sug.unstable_end:.4g} 1/s{routh}; margin "
            f"{sug.margin:.3g}x ({sug.unstable_end - sug.k_psi:.3g} 1/s)"
        )
    lines.append(f"  use: --set controller.gains.k_psi={sug.k_psi:g}")
    return "\n".join(lines)


def suggestion_report(config: Config, mission: Mission | None = None) -> str:
    """`format_suggestion` for a setup's gains (`check --suggest k_psi`); a one-line reason
    instead if the other gains are not certified."""
    try:
        return format_suggestion(suggest_k_psi(_inputs(config, mission)))
    except ValueError as exc:
        return f"suggest k_psi: {exc}"
