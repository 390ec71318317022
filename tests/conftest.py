"""Shared fixtures.

``built_fmus`` builds the project's FMUs once per test session (into
``fmus/build``, skipping the ones that are up to date) and returns their paths::

    {"Vehicle3DOF": {"2.0": Path, "3.0": Path}, "Thrusters4": {"2.0": Path, "3.0": Path}}
"""

from __future__ import annotations

from pathlib import Path

import pytest


@pytest.fixture(scope="session")
def built_fmus() -> dict[str, dict[str, Path]]:
    """Paths of the built FMUs, by model name then FMI version ("2.0", "3.0")."""
    from cosim.sim.fmus import build_fmus

    return build_fmus()
