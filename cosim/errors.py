"""Project exception types. Nothing in the project raises a bare ``Exception``."""


class CosimError(Exception):
    """Base of every error this project raises on purpose."""


class ConfigError(CosimError):
    """A scenario, campaign or CLI value is invalid; the message names the field."""


class FMUError(CosimError):
    """An FMU could not be loaded, or returned Error/Discard/Fatal while running."""


class SolverError(CosimError):
    """An optimization backend failed in a way the agent cannot fall back from."""


class LinkError(CosimError):
    """A link or network configuration or runtime problem."""


class BusError(CosimError):
    """A thruster bus (CAN or MAVLink) could not be opened or failed while running."""
