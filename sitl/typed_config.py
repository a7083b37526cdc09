"""Typed YAML configs: frozen dataclasses filled from nested mappings, with validation.

A wrong, missing or out-of-range value raises `ConfigError` whose message is one line naming
the dotted key path and the reason, quoting the value as written
(``controller.gains.kp: expected 3 numbers, got 2: [1, 2]``).
Constraints ride on the dataclass fields' metadata (`spec`): ``gt``, ``ge``, ``lt``, ``le``,
``choices``, ``length``. Both the simulator and the ground station use this loader; the
world's sections are in sitl/config.py, the ground station's in groundstation/config.py.
"""

from __future__ import annotations

import dataclasses
import math
import re
import types
import typing
from collections.abc import Mapping, Sequence
from dataclasses import field
from pathlib import Path
from typing import Any, Literal, cast

import yaml

__all__ = ["ConfigError", "apply_overrides", "from_mapping", "load_yaml", "spec", "to_plain"]


class ConfigError(ValueError):
    """A config value is wrong: the message names the key path and the reason."""


def spec(default: Any = dataclasses.MISSING, doc: str = "", **limits: Any) -> Any:
    """A dataclass field with a docstring and limits (gt, ge, lt, le, choices, length)."""
    meta = {"doc": doc, **limits}
    if isinstance(default, list | dict):
        return field(default_factory=lambda d=default: type(d)(d), metadata=meta)  # type: ignore[misc]
    if dataclasses.is_dataclass(default) and not isinstance(default, type):
        return field(default_factory=lambda d=default: d, metadata=meta)  # type: ignore[misc]
    return field(default=default, metadata=meta)


def _check_limits(value: Any, meta: Mapping[str, Any], path: str, written: Any = None) -> None:
    """`value` within the field's limits, else a ConfigError quoting `written` (the value as
    the config gave it, before conversion: an integer is not shown as a float)."""
    items = value if isinstance(value, tuple) else (value,)
    given = written if isinstance(written, list | tuple) else (written,)
    if len(given) != len(items):
        given = items
    for v, w in zip(items, given, strict=True):
        if isinstance(v, tuple):  # a nested tuple (e.g. 3-vectors): the same limits apply
            _check_limits(v, {k: meta[k] for k in ("gt", "ge", "lt", "le") if k in meta}, path, w)
            continue
        if not isinstance(v, int | float) or isinstance(v, bool):
            continue
        shown = w if isinstance(w, int | float) and not isinstance(w, bool) else v
        if "gt" in meta and not v > meta["gt"]:
            raise ConfigError(f"{path}: must be > {meta['gt']}, got {shown}")
        if "ge" in meta and not v >= meta["ge"]:
            raise ConfigError(f"{path}: must be >= {meta['ge']}, got {shown}")
        if "lt" in meta and not v < meta["lt"]:
            raise ConfigError(f"{path}: must be < {meta['lt']}, got {shown}")
        if "le" in meta and not v <= meta["le"]:
            raise ConfigError(f"{path}: must be <= {meta['le']}, got {shown}")
    if "choices" in meta and value not in meta["choices"]:
        raise ConfigError(f"{path}: must be one of {list(meta['choices'])}, got {value!r}")


def _convert(tp: Any, value: Any, path: str) -> Any:
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        inner = [a for a in args if a is not type(None)]
        return _convert(inner[0], value, path)
    if origin is Literal:
        if value not in args:
            raise ConfigError(f"{path}: must be one of {list(args)}, got {value!r}")
        return value
    if dataclasses.is_dataclass(tp):
        return from_mapping(cast(type, tp), value, path)
    if origin is tuple:
        if not isinstance(value, list | tuple):
            raise ConfigError(f"{path}: expected a list, got {value!r}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(args[0], v, f"{path}.{i}") for i, v in enumerate(value))
        if len(value) != len(args):
            noun = "numbers" if all(a is float for a in args) else "items"
            raise ConfigError(f"{path}: expected {len(args)} {noun}, got {len(value)}: {value!r}")
        return tuple(
            _convert(a, v, f"{path}.{i}") for i, (a, v) in enumerate(zip(args, value, strict=True))
        )
    if origin is dict or tp is dict:
        if not isinstance(value, Mapping):
            raise ConfigError(f"{path}: expected a mapping, got {value!r}")
        vt = args[1] if args else Any
        return {str(k): _convert(vt, v, f"{path}.{k}") for k, v in value.items()}
    if tp is Any:
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{path}: expected true or false, got {value!r}")
        return value
    if tp is float:
        if isinstance(value, str) and _number_text(value):
            raise ConfigError(
                f"{path}: expected a number, got the text {value!r} (YAML reads an exponent "
                "as a number only with a point and a sign: 1.0e+3)"
            )
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"{path}: expected a number, got {value!r}")
        if not math.isfinite(value):
            raise ConfigError(f"{path}: must be finite, got {value!r}")
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{path}: expected an integer, got {value!r}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{path}: expected a string, got {value!r}")
        return value
    raise ConfigError(f"{path}: unsupported type {tp!r}")  # pragma: no cover


_EXPONENT_TEXT = re.compile(r"[-+]?(\d+\.?\d*|\.\d+)[eE][-+]?\d+")


def _number_text(text: str) -> bool:
    """Whether `text` is a number in exponent notation that YAML 1.1 keeps as text (1e300,
    1.5e3: its floats need a point and a signed exponent)."""
    return _EXPONENT_TEXT.fullmatch(text.strip()) is not None


def from_mapping(cls: type, data: Any, path: str = "") -> Any:
    """Build the frozen dataclass `cls` from a mapping, validating every key."""
    where = path or "config"
    if data is None:
        data = {}
    if not isinstance(data, Mapping):
        raise ConfigError(f"{where}: expected a mapping, got {data!r}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    for key in data:
        if key not in fields:
            known = ", ".join(sorted(fields))
            raise ConfigError(f"{_join(path, key)}: unknown key (known: {known})")
    kwargs = {}
    for name, f in fields.items():
        key_path = _join(path, name)
        if name in data:
            value = _convert(hints[name], data[name], key_path)
        elif f.default is not dataclasses.MISSING:
            value = f.default
        elif f.default_factory is not dataclasses.MISSING:
            raw = f.default_factory()
            value = _convert(hints[name], to_plain(raw), key_path)
        else:
            raise ConfigError(f"{key_path}: missing")
        if value is not None:
            _check_limits(value, f.metadata, key_path, data.get(name))
            if "length" in f.metadata and len(value) != f.metadata["length"]:
                raise ConfigError(
                    f"{key_path}: expected {f.metadata['length']} items, got {len(value)}: "
                    f"{data.get(name)!r}"
                )
        kwargs[name] = value
    obj = cls(**kwargs)
    check = getattr(obj, "validate", None)
    if check is not None:
        check(path)
    return obj


def _join(path: str, key: Any) -> str:
    return f"{path}.{key}" if path else str(key)


def to_plain(obj: Any) -> Any:
    """A dataclass tree as plain dicts, lists and scalars (for YAML/JSON and the log)."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: to_plain(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, tuple | list):
        return [to_plain(v) for v in obj]
    if isinstance(obj, Mapping):
        return {k: to_plain(v) for k, v in obj.items()}
    return obj


def apply_overrides(data: dict, overrides: Sequence[str]) -> dict:
    """Apply ``dotted.key=value`` overrides (value parsed as YAML) to a raw config mapping.

    List items are addressed by index (``vehicles.0.sysid=3``).
    """
    for item in overrides:
        key, sep, text = item.partition("=")
        if not sep or not key:
            raise ConfigError(f"--set {item}: expected dotted.key=value")
        try:
            value = yaml.safe_load(text)
        except yaml.YAMLError as exc:
            raise ConfigError(f"{key}: cannot parse value {text!r} ({exc})") from None
        node: Any = data
        parts = key.split(".")
        for i, part in enumerate(parts):
            last = i == len(parts) - 1
            here = ".".join(parts[: i + 1])
            if isinstance(node, list):
                if not part.isdigit() or int(part) >= len(node):
                    raise ConfigError(f"{here}: no such list item")
                if last:
                    node[int(part)] = value
                else:
                    node = node[int(part)]
            elif isinstance(node, dict):
                if last:
                    node[part] = value
                else:
                    if node.get(part) is None:
                        node[part] = {}
                    node = node[part]
            else:
                raise ConfigError(f"{here}: cannot set a key inside a {type(node).__name__}")
    return data


def load_yaml(path: Path) -> dict:
    """Read a YAML mapping; a missing file or bad YAML is a ConfigError."""
    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read ({exc.strerror})") from None
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{path}: not a YAML text file (not UTF-8 at byte {exc.start})") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ConfigError(f"{path}: not valid YAML ({exc})".replace("\n", " ")) from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a mapping at the top level")
    return data
