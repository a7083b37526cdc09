"""Fixtures shared by several test modules (helpers that are not fixtures: tests/support/)."""

from __future__ import annotations

import pytest

from groundstation.config import Config, Mission, load_config, load_mission


@pytest.fixture(scope="session")
def paper() -> tuple[Config, Mission]:
    """The shipped paper experiment: its config (configs/paper_experiment.yaml) and mission."""
    config = load_config(None, [])
    return config, load_mission(config.mission_path())
