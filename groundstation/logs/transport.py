"""Where a `Recorder`'s records are encoded and written: in the call (`InlineWriter`), on a
background thread (`RecorderThread`) or in a writer process on another core
(`WriterProcess`). The file's content is the same in all three.

A record is a `LogWriter` method's name and its plain arguments (the log time in ns first);
a transport's `submit` runs it now, or hands it on in call order; `close` finishes the file
and raises the first error the writer met but a write error: that stops the recording, never
the run (`stopped` says when and why; every later record is dropped).
"""

from __future__ import annotations

import contextlib
import marshal
import multiprocessing
import os
import pickle
import queue
import signal
import threading
import traceback
from collections.abc import Callable
from pathlib import Path
from typing import Any, Protocol

from groundstation.logs.log_writer import RECORDS, LogWriter, RecordingStopped, stopped_by

__all__ = ["BATCH", "InlineWriter", "RecorderThread", "Transport", "Unwritable", "WriterProcess"]

#: Records a writer process gets at once (the caller sends no later than that).
BATCH = 64


class Transport(Protocol):
    def submit(self, name: str, *args: Any) -> None: ...

    def close(self) -> None: ...

    @property
    def stopped(self) -> RecordingStopped | None: ...


def _drop(*args: Any) -> None:
    """A record once recording has stopped."""


_DROPPED: dict[str, Callable[..., None]] = dict.fromkeys(RECORDS, _drop)


class Unwritable:
    """A log that could not even be opened: every record dropped, `stopped` says why."""

    def __init__(self, why: RecordingStopped) -> None:
        self.stopped: RecordingStopped | None = why

    def submit(self, name: str, *args: Any) -> None:
        """Dropped."""

    def close(self) -> None:
        """Nothing to finish."""


class InlineWriter:
    """Each record encoded and written in the call."""

    def __init__(self, writer: LogWriter) -> None:
        self._writer = writer
        self._ops: dict[str, Callable[..., None]] = {n: getattr(writer, n) for n in RECORDS}
        self.stopped: RecordingStopped | None = None

    def submit(self, name: str, *args: Any) -> None:
        try:
            self._ops[name](*args)
        except OSError as exc:  # the file cannot take more: stop recording, go on
            self.stopped = self._writer.stop(stopped_by(args[0], exc))
            self._ops = _DROPPED

    def close(self) -> None:
        if self.stopped is None:
            self.stopped = self._writer.close()


class RecorderThread:
    """A thread that runs, in call order, the calls queued for `inner` (a recorder: `call`
    queues a ``write_*`` call as it is, its records being immutable) and the records queued
    for `inner_submit` (the inner recorder's own transport: `submit`). The caller only
    queues; the thread takes the numbers out, encodes and writes (holding the GIL while it
    does)."""

    def __init__(self, inner: Any, inner_submit: Callable[..., None]) -> None:
        self._inner = inner  # its `stopped`: this thread's
        self._inner_submit = inner_submit
        self._error: BaseException | None = None
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        self._thread = threading.Thread(target=self._drain, name="recorder", daemon=True)
        self._thread.start()

    def call(self, name: str, *args: Any, **kwargs: Any) -> None:
        self._check()
        self._queue.put((name, None, args, kwargs))

    def submit(self, name: str, *args: Any) -> None:
        self._check()
        self._queue.put((None, name, args, None))

    def close(self) -> None:
        self._queue.put(None)
        self._thread.join()
        self._inner.close()
        self._check()

    @property
    def stopped(self) -> RecordingStopped | None:
        return self._inner.stopped

    def _check(self) -> None:
        if self._error is not None:
            raise RuntimeError("recorder thread failed") from self._error

    def _drain(self) -> None:
        inner, submit = self._inner, self._inner_submit
        while (item := self._queue.get()) is not None:
            if self._error is not None or inner.stopped is not None:
                continue
            call, record, args, kwargs = item
            try:
                if call is not None:
                    getattr(inner, call)(*args, **kwargs)
                else:
                    submit(record, *args)
            except BaseException as exc:
                self._error = exc


class WriterProcess:
    """A writer process (forked where the platform can, else spawned) that encodes and
    writes the records the caller hands over in batches of `BATCH`, at least every `send_ns`
    of log time; it flushes `send_ns` earlier than `flush_ns`, so a SIGKILL of either process
    still loses at most `flush_ns` of log time, and killing the caller alone loses only its
    last batch (the writer process then finishes the file). The writer process reports a
    write error at once; the caller hears it at its next batch and drops what follows, as
    when the writer process is gone."""

    def __init__(self, path: Path, chunk_size: int, compression: str, flush_ns: int) -> None:
        self._send_ns = flush_ns // 10
        self._next_send = 0
        self._batch: list = []
        forked = "fork" in multiprocessing.get_all_start_methods()
        ctx: Any = multiprocessing.get_context("fork" if forked else "spawn")
        mine, theirs = ctx.Pipe()
        args = (path, chunk_size, compression, flush_ns - self._send_ns)
        self._process = ctx.Process(
            target=_serve, args=(theirs, mine, args, forked), name="recorder", daemon=True
        )
        self._process.start()
        theirs.close()
        self._conn: Any = mine
        self.stopped: RecordingStopped | None = None

    def submit(self, name: str, *args: Any) -> None:
        if self.stopped is not None:
            return
        batch = self._batch
        batch.append((name, args))
        if len(batch) >= BATCH or args[0] >= self._next_send:
            self._send()
            self._next_send = args[0] + self._send_ns

    def close(self) -> None:
        if self._conn is not None:
            try:
                self._send()
            finally:
                self._stop()

    def _send(self) -> None:
        if not self._batch:
            return
        conn = self._conn
        try:
            conn.send_bytes(_pack(self._batch))
            self._batch = []
            while conn.poll():  # the writer process's word, if it has one
                self._heard(conn.recv())
        except (EOFError, OSError):  # the writer process is gone
            self._batch = []
            self._stop()

    def _heard(self, answer: tuple) -> str | None:
        """Take the writer process's ``("stopped", t, reason)`` (recording stopped) or its
        ``("end", error, stopped)``; returns the end's error text."""
        if answer[0] == "stopped":
            self._stopped(RecordingStopped(answer[1], answer[2]))
            return None
        _, error, stopped = answer
        if stopped is not None:
            self._stopped(RecordingStopped(*stopped))
        return error or None

    def _stopped(self, why: RecordingStopped) -> None:
        if self.stopped is None:
            self.stopped = why
        self._batch = []

    def _stop(self) -> None:
        """End the writer process (what it has is written, the file finished or stopped
        where a write error left it); raise its error other than a write error, if any."""
        conn, self._conn = self._conn, None
        if conn is None:
            return
        error = None
        try:
            with contextlib.suppress(OSError):
                conn.send_bytes(b"")
            while (answer := conn.recv())[0] != "end":
                self._heard(answer)
            error = self._heard(answer)
        except (EOFError, OSError):
            self._process.join(timeout=5.0)
            code = self._process.exitcode
            how = f"killed by signal {-code}" if code is not None and code < 0 else f"exit {code}"
            at = max(self._next_send - self._send_ns, 0) * 1e-9
            self._stopped(
                RecordingStopped(at, f"the writer process ended without finishing the file ({how})")
            )
        finally:
            conn.close()
            self._process.join()
        if error is not None:
            raise RuntimeError(f"recorder process failed:\n{error}")


def _pack(batch: list) -> bytes:
    """A batch of (record, args) for the writer process: marshal (plain values, fast), or
    pickle when a value is not plain (a numpy scalar in a `write_json` message ...)."""
    try:
        return b"m" + marshal.dumps(batch)
    except ValueError:
        return b"p" + pickle.dumps(batch, protocol=pickle.HIGHEST_PROTOCOL)


def _unpack(data: bytes) -> list:
    return marshal.loads(data[1:]) if data[:1] == b"m" else pickle.loads(data[1:])


def _serve(conn: Any, parent_end: Any, args: tuple, forked: bool) -> None:
    """The writer process: write every batch the recorder sends until it says stop (an empty
    message) or its end of the pipe closes (the recorder's process died: the file is then
    finished all the same). On a write error it says ``("stopped", t, reason)`` at once and
    drops what follows; its last word is ``("end", error, stopped)``: the first other error
    (text) or None, and how the recording stopped, if it did ((t, reason) or None). A forked
    one first closes every file it inherited but its pipe and stdio, so the sockets and files
    of the recorder's process close when that process closes them."""
    parent_end.close()
    if forked:
        keep = conn.fileno()
        os.closerange(3, keep)
        os.closerange(keep + 1, os.sysconf("SC_OPEN_MAX"))
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the recorder's to handle
    if hasattr(signal, "SIGXFSZ"):  # a file-size limit is a write error (EFBIG), not death
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    error: str | None = None
    stopped: RecordingStopped | None = None
    writer: LogWriter | None = None
    try:
        writer = LogWriter(*args)
    except OSError as exc:
        stopped = stopped_by(0, exc)
        with contextlib.suppress(BrokenPipeError, OSError):
            conn.send(("stopped", stopped.t, stopped.reason))
    try:
        while True:
            try:
                data = conn.recv_bytes()
            except (EOFError, OSError):
                break
            if not data:
                break
            if error is not None or stopped is not None or writer is None:
                continue
            try:
                for name, values in _unpack(data):
                    stopped = writer.run(name, values)
                    if stopped is not None:
                        conn.send(("stopped", stopped.t, stopped.reason))
                        break
            except Exception:
                error = traceback.format_exc(limit=4)
    finally:
        if writer is not None and stopped is None:
            stopped = writer.close()
        with contextlib.suppress(BrokenPipeError, OSError):
            conn.send(("end", error, None if stopped is None else (stopped.t, stopped.reason)))
