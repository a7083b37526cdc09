"""Helpers shared by the tests: wire-level simulator runs, a pty console, synthetic logs."""

from __future__ import annotations

from pathlib import Path

from sitl.model.rigid import RigidParams

REPO = Path(__file__).resolve().parents[2]
"""The repository's root."""


def paper_rigid_params() -> RigidParams:
    """The rigid plant of P&D Section X: IRIS+ M = 1.442 kg, a 0.33 kg bar 2 m long
    (J = m L^2 / 12), cables l = 1.4 m attached at d = +-1 m."""
    return RigidParams(
        gravity=9.81,
        bar_mass=0.33,
        bar_inertia=0.33 * 2.0**2 / 12.0,
        vehicle_masses=(1.442, 1.442),
        cable_lengths=(1.4, 1.4),
        attachments=(1.0, -1.0),
    )
