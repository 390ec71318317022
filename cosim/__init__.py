"""Co-simulation master, scenarios, campaigns and HIL runtime for cooperative docking."""

from importlib import metadata

try:
    __version__ = metadata.version("dock-cosim")  # the one version: pyproject.toml's
except metadata.PackageNotFoundError:  # pragma: no cover - a source tree that was never installed
    __version__ = "unknown"
