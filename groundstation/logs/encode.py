"""The log's encodings: JSON of fixed-shape records from templates (the recorder's hot path),
JSON of any other record, and the log's times in nanoseconds.

A record of fixed shape (its keys, their order and its constants never change; only numbers
do) is described once as a *shape*: the record's dict with `V` at every leaf that varies.
`Template(shape)` turns it into a bytes format with ``%s`` at those leaves; `Template.json`
fills it from the flat list of values in leaf order (one `orjson.dumps` of the list, split
at its commas), and `Template.fill` gives the same record as a dict. The bytes are exactly
``orjson.dumps(template.fill(values))``: the same shortest round-trip floats, NaN and
infinities as null (tests/groundstation/logs/test_recorder.py checks it record by record).

Any other record is JSON through `dumps_record` (config objects, paths, enums and numpy values
through `plain`). Times: s -> the log's non-negative integer ns through `ns`.
"""

from __future__ import annotations

import dataclasses
import enum
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import orjson

__all__ = ["Template", "V", "dumps", "dumps_record", "ns", "plain", "xyz", "xyzw"]

_OPTIONS = orjson.OPT_SERIALIZE_NUMPY


class _Leaf:
    """The marker of a varying leaf in a shape."""

    def __repr__(self) -> str:
        return "V"


V: Any = _Leaf()
_MARK = "\x00"  # a varying leaf while the format is made: orjson writes it "\u0000"


def dumps(value: Any) -> bytes:
    """Compact JSON (orjson, numpy values allowed, NaN and infinities as null)."""
    return orjson.dumps(value, option=_OPTIONS)


def plain(obj: Any) -> Any:
    """JSON fallback for config values and records: dataclasses, paths, enums, numpy."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return dataclasses.asdict(obj)
    if isinstance(obj, np.ndarray | np.generic):
        return obj.tolist()
    if isinstance(obj, tuple):
        return list(obj)
    if isinstance(obj, enum.Enum):
        return obj.value
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"cannot write {type(obj).__name__} to the log")


def dumps_record(msg: Any) -> bytes:
    """Compact JSON of a record (orjson: shortest round-trip floats, NaN and infinities as
    null, since JSON has neither; numpy values and config objects through `plain`)."""
    return orjson.dumps(msg, default=plain, option=_OPTIONS)


def ns(t: float) -> int:
    """Seconds (float) -> the log's non-negative integer nanoseconds."""
    return round(t * 1e9) if t > 0.0 else 0


def xyz() -> dict:
    """The shape of a Foxglove Vector3 / Point3 of varying x, y, z."""
    return {"x": V, "y": V, "z": V}


def xyzw() -> dict:
    """The shape of a Foxglove Quaternion of varying x, y, z, w."""
    return {"x": V, "y": V, "z": V, "w": V}


def _marked(shape: Any) -> Any:
    if shape is V:
        return _MARK
    if isinstance(shape, dict):
        return {k: _marked(v) for k, v in shape.items()}
    if isinstance(shape, list | tuple):
        return [_marked(v) for v in shape]
    return shape


def _filled(shape: Any, values: Iterator[Any]) -> Any:
    if shape is V:
        return next(values)
    if isinstance(shape, dict):
        return {k: _filled(v, values) for k, v in shape.items()}
    if isinstance(shape, list | tuple):
        return [_filled(v, values) for v in shape]
    return shape


class Template:
    """The JSON format of one record shape (see the module docstring)."""

    def __init__(self, shape: dict) -> None:
        self.shape = shape
        text = orjson.dumps(_marked(shape)).replace(b"%", b"%%")
        self.format = text.replace(b'"\\u0000"', b"%s")
        self.leaves = text.count(b'"\\u0000"')

    def json(self, values: Sequence[Any], *tail: bytes) -> bytes:
        """The record's JSON: `values` (numbers, bools or None: one per leaf, in order), then
        `tail`, already-encoded JSON of the last leaves (lists, strings, objects)."""
        parts = dumps(values)[1:-1].split(b",") if values else []
        return self.format % (*parts, *tail)

    def fill(self, values: Sequence[Any]) -> dict:
        """The record as a dict: `values` (every leaf, tail ones included) in leaf order."""
        it = iter(values)
        out = _filled(self.shape, it)
        if next(it, it) is not it:
            raise ValueError("Template.fill: more values than leaves")
        return out
