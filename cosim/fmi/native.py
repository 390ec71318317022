"""The FMI master's C layer, :mod:`cosim.fmi._stepping` (``setup.py`` builds it).

Imported here once, so that a checkout whose extension was not built, or was built from
an older source, says so in one line.
"""

#: The interface version of ``_stepping.c`` this checkout's Python layer is written for.
STEPPING_VERSION = 1

try:
    from cosim.fmi import _stepping as stepping
except ImportError as error:  # (a fresh clone before `make setup`, or a Python the extension was not built for)
    raise ImportError("cosim.fmi._stepping, the FMI master's C layer, is not built for this Python: "
                      "run `make setup` (or `pip install -e .`)") from error
if getattr(stepping, "VERSION", None) != STEPPING_VERSION:
    raise ImportError(f"cosim.fmi._stepping is built from another source (interface version "
                      f"{getattr(stepping, 'VERSION', 'unknown')}, this checkout needs {STEPPING_VERSION}): run `make setup`")

__all__ = ["stepping", "STEPPING_VERSION"]
