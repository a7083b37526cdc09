"""The lock (requirements/ci.txt) matches pyproject.toml: no drift.

The development and CI environment installs from the lock (`.ci/run`, the README's test
command), every package at an exact version with its hashes; users' `pip install .` keeps
pyproject's lower bounds. `.ci/lock` refreshes the lock after a change to pyproject.
"""

from __future__ import annotations

import re
import sys
import tomllib

from packaging.requirements import Requirement
from packaging.utils import canonicalize_name
from packaging.version import Version

from tests.support import REPO

LOCK = REPO / "requirements" / "ci.txt"
EXTRAS = ("dev", "interop", "mocap-other")  # what `.ci/run` installs


def _pins() -> dict[str, tuple[Version, int]]:
    """name -> (pinned version, number of hashes) of every package in the lock."""
    pins: dict[str, tuple[Version, int]] = {}
    name = ""
    for line in LOCK.read_text().splitlines():
        m = re.match(r"^([A-Za-z0-9_.\-]+)==([^\s\\;]+)", line)
        if m:
            name = canonicalize_name(m[1])
            assert name not in pins, f"{name} pinned twice"
            pins[name] = (Version(m[2]), 0)
        elif line.strip().startswith("--hash=sha256:") and name:
            version, hashes = pins[name]
            pins[name] = (version, hashes + 1)
    return pins


def _direct() -> list[Requirement]:
    pyproject = tomllib.loads((REPO / "pyproject.toml").read_text())
    reqs = list(pyproject["project"]["dependencies"]) + list(pyproject["build-system"]["requires"])
    for extra in EXTRAS:
        reqs += pyproject["project"]["optional-dependencies"][extra]
    return [Requirement(r) for r in reqs]


def test_every_package_is_pinned_exactly_with_hashes() -> None:
    pins = _pins()
    assert len(pins) > 30
    for name, (_, hashes) in pins.items():
        assert hashes >= 1, f"{name} has no --hash in the lock"
    text = LOCK.read_text()
    assert "--index-url" not in text and "--find-links" not in text  # no host named


def test_every_direct_dependency_is_locked_within_its_bounds() -> None:
    pins = _pins()
    for req in _direct():
        name = canonicalize_name(req.name)
        assert name in pins, f"pyproject needs {req}; the lock lacks it: run .ci/lock"
        version, _ = pins[name]
        assert req.specifier.contains(version, prereleases=True), (
            f"the lock pins {name}=={version}, outside pyproject's {req}: run .ci/lock"
        )
    assert "distributed" in pins  # dask[distributed]: --strip-extras locks the extra's package


def test_the_lock_was_compiled_for_this_python_with_ci_extras() -> None:
    header = LOCK.read_text().split("\n", 8)
    m = re.search(r"pip-compile with Python (\d+)\.(\d+)", "\n".join(header))
    assert m, "the lock's header names the Python it was compiled for"
    locked = (int(m[1]), int(m[2]))
    assert sys.version_info[:2] == locked, (
        f"the lock is for Python {locked[0]}.{locked[1]}; this is "
        f"{sys.version_info[0]}.{sys.version_info[1]} (tested: README, 'Python versions')"
    )
    pyproject = tomllib.loads((REPO / "pyproject.toml").read_text())
    assert Requirement(f"python{pyproject['project']['requires-python']}").specifier.contains(
        f"{locked[0]}.{locked[1]}"
    )
    for extra in EXTRAS:
        assert f"--extra={extra}" in LOCK.read_text()
