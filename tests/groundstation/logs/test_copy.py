"""Copying a log into a new one (groundstation/logs/copy.py, what a replay's new log holds):
chunk by chunk when the ids and the compression match, else message by message; the same
messages either way, readable by the `mcap` package in log-time order."""

from __future__ import annotations

import io
from pathlib import Path

import pytest
from mcap.opcode import Opcode
from mcap.reader import make_reader
from mcap.writer import Writer

from groundstation.config import load_config, load_mission
from groundstation.logs.copy import LogCopy, log_channels
from groundstation.logs.recorder import Recorder
from groundstation.sim.rigid import run_simulation
from mocap.mcap_source import iter_raw, iter_records


@pytest.fixture(scope="module")
def sim_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    config = load_config(None, [])
    log = tmp_path_factory.mktemp("copy") / "sim.mcap"
    run_simulation(config, load_mission(config.mission_path()), log, duration=2.5)
    return log


def _copy(log: Path, out: Path, topics: list[str] | None = None, compression: str = "zstd"):
    """A new log (inline writer) holding `log` copied, plus one message of its own at 1 s."""
    rec = Recorder(out, compression=compression, writer="inline")
    rec.copy_from(log, topics)
    rec.copy_until(1e9)
    rec.write_raw("/own", "groundstation.Config", b"", 1_000_000_000, 0, 0, b"{}")
    rec.copy_until(float("inf"))
    rec.close()
    return out


def _messages(path: Path) -> dict[str, list[tuple]]:
    out: dict[str, list[tuple]] = {}
    for m in iter_raw(path):
        out.setdefault(m.topic, []).append(m[1:])
    return out


def _chunks(path: Path) -> list[bytes]:
    return [r for _, r in iter_records(path, [Opcode.CHUNK])]


def test_whole_log_is_copied_chunk_by_chunk_with_every_message(
    sim_log: Path, tmp_path: Path
) -> None:
    out = _copy(sim_log, tmp_path / "copy.mcap")
    original = _chunks(sim_log)
    assert len(original) >= 3 and set(original) <= set(_chunks(out))  # the same bytes
    copied = _messages(out)
    assert copied.pop("/own") == [(1_000_000_000, 0, 0, b"{}")]
    assert copied == _messages(sim_log)
    with sim_log.open("rb") as f:
        before = make_reader(f).get_summary()
    with out.open("rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        times = [m.log_time for _, _, m in reader.iter_messages(log_time_order=True)]
    st = summary.statistics
    assert st.message_count == len(times) == before.statistics.message_count + 1
    assert times == sorted(times)
    assert (st.message_start_time, st.message_end_time) == (
        before.statistics.message_start_time,
        before.statistics.message_end_time,
    )
    by_topic = {c.topic: st.channel_message_counts[c.id] for c in summary.channels.values()}
    assert by_topic == {t: len(v) for t, v in _messages(out).items()}
    # a reader without seeking (the records in file order, the channels from the chunks)
    linear = make_reader(_Unseekable(out.read_bytes()))
    assert sum(1 for _ in linear.iter_messages()) == len(times)


class _Unseekable(io.RawIOBase):
    def __init__(self, data: bytes) -> None:
        self._data = io.BytesIO(data)

    def readable(self) -> bool:
        return True

    def seekable(self) -> bool:
        return False

    def readinto(self, b) -> int:  # type: ignore[no-untyped-def]
        return self._data.readinto(b)


def test_message_by_message_copy_gives_the_same_messages(sim_log: Path, tmp_path: Path) -> None:
    """Some topics (all of them, named), or another compression: no chunk is copied as is."""
    everything = sorted(_messages(sim_log))
    named = _copy(sim_log, tmp_path / "named.mcap", topics=everything)
    lz4 = _copy(sim_log, tmp_path / "lz4.mcap", compression="lz4")
    for out in (named, lz4):
        assert not set(_chunks(sim_log)) & set(_chunks(out))
        copied = _messages(out)
        copied.pop("/own")
        assert copied == _messages(sim_log)
    few = _copy(sim_log, tmp_path / "few.mcap", topics=["/rc/uav1", "/config"])
    assert set(_messages(few)) >= {"/rc/uav1", "/config", "/own"}
    assert "/mocap/bar" not in _messages(few)


def test_killed_log_whose_last_chunk_lost_its_indexes(sim_log: Path, tmp_path: Path) -> None:
    """Cut right after the second chunk: its message indexes are gone, its messages are
    copied one by one; the messages after the cut are not in the copy."""
    data = sim_log.read_bytes()
    second = _chunks(sim_log)[1]
    cut = data.index(second) + len(second)
    killed = tmp_path / "killed.mcap"
    killed.write_bytes(data[:cut])
    _, channels, span = log_channels(killed)
    assert span is None and {c[0] for c in channels.values()} >= {"/mocap/bar", "/rc/uav1"}
    copied = _messages(_copy(killed, tmp_path / "copy.mcap"))
    copied.pop("/own")
    assert copied == _messages(killed) and sum(map(len, copied.values())) > 0


def test_copy_until_copies_what_is_due_once(sim_log: Path, tmp_path: Path) -> None:
    """Into a stock mcap Writer: nothing before the first message, then everything, once."""
    with (tmp_path / "step.mcap").open("wb") as f:
        writer = Writer(f)
        writer.start()
        schemas: dict[str, int] = {}

        def channel(topic: str, name: str, data: bytes | None) -> int:
            if name not in schemas:
                schemas[name] = writer.register_schema(name, "jsonschema", data or b"{}")
            return writer.register_channel(topic, "json", schemas[name])

        copy = LogCopy(sim_log, None, writer, channel)
        times = [m.log_time for m in iter_raw(sim_log)]
        assert copy.until(min(times) - 1) is None
        assert copy.until(float("inf")) == max(times)
        assert copy.until(float("inf")) is None
        writer.finish()
    assert _messages(tmp_path / "step.mcap") == _messages(sim_log)
