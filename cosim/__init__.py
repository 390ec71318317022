"""Co-simulation master, scenarios, campaigns and HIL runtime for cooperative docking."""

__version__ = "0.1.0"
