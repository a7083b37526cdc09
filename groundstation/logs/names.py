"""Log file names: the one place the timestamped default is built, and no overwrite."""

from __future__ import annotations

from datetime import datetime
from pathlib import Path

__all__ = ["default_log_path", "new_log_path", "unused_path"]


def default_log_path(directory: str | Path, kind: str, now: datetime | None = None) -> Path:
    """``<directory>/<kind>-YYYYmmdd-HHMMSS.mcap`` (local time): kind is sim, fly, ..."""
    stamp = (now or datetime.now()).strftime("%Y%m%d-%H%M%S")
    return Path(directory) / f"{kind}-{stamp}.mcap"


def unused_path(path: str | Path) -> Path:
    """`path` if no file has that name, else the first free ``<stem>-N<suffix>`` (N = 1, 2 ...):
    a log is never overwritten."""
    path = Path(path)
    if not path.exists():
        return path
    suffix = "".join(path.suffixes[-2:]) if path.name.endswith(".replay.mcap") else path.suffix
    stem = path.name[: len(path.name) - len(suffix)]
    n = 1
    while (candidate := path.with_name(f"{stem}-{n}{suffix}")).exists():
        n += 1
    return candidate


def new_log_path(given: str | Path | None, directory: str | Path, kind: str) -> Path:
    """The log a command writes: `given` (``--log``) or the timestamped default, made unused."""
    return unused_path(given if given is not None else default_log_path(directory, kind))
