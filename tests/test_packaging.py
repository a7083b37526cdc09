"""Packaging: the README's test command is what CI runs, with the type checker; py.typed in
each package; project metadata; the optional extras (issue: the operator's tool)."""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_ci_runs_exactly_the_readme_test_command() -> None:
    readme = (ROOT / "README.md").read_text()
    blocks = re.findall(r"```\n(.*?)\n```", readme, re.S)
    test_commands = [b for b in blocks if "pytest" in b]
    assert len(test_commands) == 1
    ci = [line for line in (ROOT / ".ci/run").read_text().splitlines() if "pytest" in line]
    assert ci == test_commands
    assert "mypy groundstation mocap sitl" in ci[0] and "ruff check ." in ci[0]


def test_packages_are_typed_and_described() -> None:
    for package in ("groundstation", "mocap", "sitl"):
        assert (ROOT / package / "py.typed").is_file(), package
    meta = tomllib.loads((ROOT / "pyproject.toml").read_text())
    project = meta["project"]
    assert "Typing :: Typed" in project["classifiers"]
    extras = project["optional-dependencies"]
    assert any(d.startswith("foxglove-sdk") for d in extras["live"])
    dev = " ".join(extras["dev"])
    assert "foxglove-sdk" in dev and "websockets" in dev and "mypy" in dev
    assert meta["tool"]["mypy"]["files"] == ["groundstation", "mocap", "sitl"]
