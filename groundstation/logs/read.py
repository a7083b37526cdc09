"""Reading logs back: messages by topic, the config, and recovery of files whose writer died.

A finished log ends in MCAP's footer; a log whose process was killed has none and may end
in a torn record. Both are read by the same linear scan of the data section
(`mocap.mcap_source.iter_raw`: Channel and Message records, in and out of chunks), which
stops quietly at the last whole record, so a killed log gives everything up to its last
flushed chunk (docs/log-schema.md).
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from pathlib import Path

from mcap.writer import MCAP0_MAGIC

from mocap.mcap_source import read_json_messages

__all__ = ["LogError", "is_complete", "read_config", "read_messages"]


class LogError(ValueError):
    """A log lacks what was asked of it (one line, for the CLI)."""


def read_messages(
    path: Path | str, topics: Iterable[str] | None = None
) -> Iterator[tuple[str, int, int, dict]]:
    """(topic, log_time ns, publish_time ns, message dict), in file (write) order.

    topics: only these (all if None). Works on finished and on killed files.
    """
    if not Path(path).is_file():
        raise LogError(f"log not found: {path}")
    return read_json_messages(path, topics)


def read_config(path: Path | str) -> dict:
    """The resolved config the run used (the first ``/config`` message)."""
    for _, _, _, msg in read_messages(path, ["/config"]):
        return msg
    raise LogError(f"{path}: the log carries no /config message")


def is_complete(path: Path | str) -> bool:
    """True if the file ends with MCAP's closing magic (the writer finished it)."""
    with open(path, "rb") as f:
        f.seek(0, 2)
        if f.tell() < 2 * len(MCAP0_MAGIC):
            return False
        f.seek(-len(MCAP0_MAGIC), 2)
        return f.read() == MCAP0_MAGIC
