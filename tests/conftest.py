"""Shared fixtures.

``built_fmus`` builds the project's FMUs once per test session (into
``fmus/build``, skipping the ones that are up to date) and returns their paths::

    {"Vehicle3DOF": {"2.0": Path, "3.0": Path}, "Thrusters4": {"2.0": Path, "3.0": Path}}

``fmu_paths`` is the FMI 2.0 set, model name -> path, as a scenario's plant takes it.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from cosim.sim.fmus import build_fmus


@pytest.fixture(scope="session")
def built_fmus() -> dict[str, dict[str, Path]]:
    """Paths of the built FMUs, by model name then FMI version ("2.0", "3.0")."""
    return build_fmus()


@pytest.fixture(scope="session")
def fmu_paths(built_fmus) -> dict[str, Path]:
    """The FMI 2.0 FMUs by model name (what ``plant.fmi_version: "2.0"``, the default, runs)."""
    return {model: versions["2.0"] for model, versions in built_fmus.items()}
