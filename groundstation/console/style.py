"""Colour on a terminal only: PASS green, FAIL red, LAND and KILLED bold; ``NO_COLOR`` off.

https://no-color.org: a non-empty ``NO_COLOR`` turns colour off; so do ``TERM=dumb`` and any
stream that is not a terminal (a pipe, a file, a CI log), which get plain text.
"""

from __future__ import annotations

import os
import re
from collections.abc import Callable
from typing import Any, TextIO

__all__ = ["colour_enabled", "paint", "styled_printer"]

_CODES = {"PASS": "32", "FAIL": "31", "LAND": "1", "KILLED": "1"}
_WORDS = re.compile(r"\b(PASS|FAIL|LAND|KILLED)\b")


def colour_enabled(stream: Any) -> bool:
    """True if `stream` is a terminal and neither ``NO_COLOR`` nor ``TERM=dumb`` says no."""
    if os.environ.get("NO_COLOR") or os.environ.get("TERM") == "dumb":
        return False
    isatty = getattr(stream, "isatty", None)
    return bool(isatty is not None and isatty())


def paint(text: str, colour: bool = True) -> str:
    """`text` with the words PASS, FAIL, LAND, KILLED coloured (ANSI) when `colour`."""
    if not colour:
        return text
    return _WORDS.sub(lambda m: f"\x1b[{_CODES[m.group(1)]}m{m.group(1)}\x1b[0m", text)


def styled_printer(stream: TextIO) -> Callable[[str], None]:
    """A `print` for `stream` that paints when `stream` is a terminal (decided once)."""
    colour = colour_enabled(stream)

    def echo(text: str) -> None:
        print(paint(text, colour), file=stream, flush=True)

    return echo
