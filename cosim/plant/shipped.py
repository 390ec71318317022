"""The project's own FMUs: built from ``fmus/`` (C sources) on demand, located by model and FMI version."""

from __future__ import annotations

from pathlib import Path

from cosim.errors import ConfigError, FMUError
from cosim.fmi import build as fmu_build


def build_fmus(out_dir: Path | None = None, force: bool = False) -> dict[str, dict[str, Path]]:
    """Build all FMUs; ``{"Vehicle3DOF": {"2.0": path, "3.0": path}, ...}``.

    Raises
    ------
    ConfigError
        The C sources are missing (an installation without the source tree).
    FMUError
        The build failed (the message names the model and FMI version).
    """
    if not fmu_build.COMMON_DIR.is_dir():
        raise ConfigError(f"FMU sources not found: {fmu_build.FMUS_DIR} (cosim fmu build needs the source tree)")
    try:
        return fmu_build.build_all(fmu_build.DEFAULT_OUT_DIR if out_dir is None else out_dir, force=force)
    except fmu_build.FMUBuildError as error:
        raise FMUError(str(error)) from error


def locate_fmus(fmi_version: str) -> dict[str, Path]:
    """Paths of the built FMUs for ``fmi_version``, building any that are missing or stale."""
    return {model: versions[fmi_version] for model, versions in build_fmus().items()}
