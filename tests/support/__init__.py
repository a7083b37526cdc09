"""Helpers shared by the tests: wire-level simulator runs, a pty console, synthetic logs."""

from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
"""The repository's root."""
