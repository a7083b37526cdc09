"""Optional dependencies (the package's extras): import one or say which extra to install."""

from __future__ import annotations

import importlib
from types import ModuleType

__all__ = ["MissingExtraError", "import_extra"]


class MissingExtraError(RuntimeError):
    """An optional dependency is not installed; the message names the extra to install."""


def import_extra(module: str, extra: str, what: str) -> ModuleType:
    """`module` imported, or MissingExtraError: "`what` needs `module`: pip install
    '...[extra]'"."""
    try:
        return importlib.import_module(module)
    except ImportError:
        raise MissingExtraError(
            f"{what} needs {module.split('.')[0]}: pip install 'bar-groundstation[{extra}]'"
        ) from None
