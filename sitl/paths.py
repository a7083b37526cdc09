"""Where the shipped configs live: inside the installed package, or in the source tree."""

from __future__ import annotations

from pathlib import Path

__all__ = ["configs_dir", "default_config_path", "resolve_config_path"]


def configs_dir() -> Path:
    """The `configs` folder: packaged as sitl/configs by the wheel, else the repo's own."""
    packaged = Path(__file__).resolve().parent / "configs"
    if packaged.is_dir():
        return packaged
    return Path(__file__).resolve().parent.parent / "configs"


def default_config_path() -> Path:
    """The paper's experiment (Pereira & Dimarogonas, Section X)."""
    return configs_dir() / "paper_experiment.yaml"


def resolve_config_path(name: str | Path) -> Path:
    """A path is a path: `name` as given, never silently a shipped file of the same name (copy
    one out with ``groundstation configs copy NAME DEST``)."""
    return Path(name)
