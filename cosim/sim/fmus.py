"""The project's own FMUs: built from ``fmus/`` (C sources) on demand, located by model and FMI version."""

from __future__ import annotations

import importlib.util
from pathlib import Path
from types import ModuleType

from cosim.errors import ConfigError, FMUError

FMUS_DIR = Path(__file__).resolve().parents[2] / "fmus"


def load_fmu_builder() -> ModuleType:
    """Load ``fmus/build.py`` (it is not part of an importable package).

    Raises
    ------
    ConfigError
        The file is missing (e.g. an installation without the source tree).
    """
    path = FMUS_DIR / "build.py"
    if not path.is_file():
        raise ConfigError(f"FMU build script not found: {path} (cosim fmu build needs the source tree)")
    spec = importlib.util.spec_from_file_location("dock_cosim_fmus_build", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def build_fmus(out_dir: Path | None = None, force: bool = False) -> dict[str, dict[str, Path]]:
    """Build all FMUs; ``{"Vehicle3DOF": {"2.0": path, "3.0": path}, ...}``.

    Raises
    ------
    FMUError
        The build failed (the message names the model and FMI version).
    """
    builder = load_fmu_builder()
    try:
        return builder.build_all(builder.DEFAULT_OUT_DIR if out_dir is None else out_dir, force=force)
    except builder.FMUBuildError as error:
        raise FMUError(str(error)) from error


def locate_fmus(fmi_version: str) -> dict[str, Path]:
    """Paths of the built FMUs for ``fmi_version``, building any that are missing or stale."""
    return {model: versions[fmi_version] for model, versions in build_fmus().items()}
