"""What identify found: one `Estimate` per quantity, the `Identification` of some logs."""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["Estimate", "Identification"]


@dataclass(frozen=True)
class Estimate:
    """One identified quantity: its config key (None: not a config value), the config's
    value, the estimate and the half-width of its 95 % interval (None with `note` saying
    what the log lacks), the unit, and the fit's rms residual (or None)."""

    name: str
    key: str | None
    config: float | None
    value: float | None
    interval: float | None
    unit: str
    note: str = ""
    residual: float | None = None


@dataclass(frozen=True)
class Identification:
    estimates: tuple[Estimate, ...]
    logs: tuple[str, ...]

    def get(self, name: str) -> Estimate:
        for e in self.estimates:
            if e.name == name:
                return e
        raise KeyError(name)
