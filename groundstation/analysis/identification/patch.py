"""identify's patch: the estimates that are config values as ``--set`` overrides, written to
and read from a YAML file of dotted keys.
"""

from __future__ import annotations

from pathlib import Path

import yaml

from groundstation.analysis.identification.regression import Z95, pooled
from groundstation.analysis.identification.results import Identification

__all__ = ["load_patch", "patch_overrides", "patch_values", "write_patch"]


def patch_values(ident: Identification) -> dict[str, float]:
    """Dotted config key -> estimate, for the estimates that are config values."""
    out: dict[str, float] = {}
    for e in ident.estimates:
        if e.key is not None and e.value is not None:
            out[e.key] = round(float(e.value), 5)
    bars = [
        (e.value, e.interval / Z95)
        for e in ident.estimates
        if e.name.startswith("bar mass") and e.value is not None and e.interval
    ]
    if bars:  # the warm start: the integral starts where it holds this bar (Theorem 5)
        out["controller.integral_init_bar_mass"] = round(pooled(bars)[0], 5)
    return out


def patch_overrides(ident: Identification) -> list[str]:
    """The patch as `--set`-style ``key=value`` items."""
    return [f"{k}={v}" for k, v in patch_values(ident).items()]


def write_patch(ident: Identification, path: Path | str) -> None:
    """A YAML mapping of dotted keys (``--set`` keys) to the estimates."""
    text = "# groundstation identify: " + ", ".join(ident.logs) + "\n"
    text += "# apply with: groundstation sim --set KEY=VALUE for each line\n"
    text += yaml.safe_dump(patch_values(ident), sort_keys=False)
    Path(path).write_text(text)


def load_patch(path: Path | str) -> list[str]:
    """A patch file as `--set` overrides (ConfigError-free: keys are validated on use)."""
    data = yaml.safe_load(Path(path).read_text()) or {}
    return [f"{k}={v}" for k, v in data.items()]
