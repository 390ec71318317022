"""The negotiation codec's C layer, :mod:`links.negotiation._wire` (``setup.py`` builds it).

Imported here once, so that a checkout whose extension was not built, or was built from
an older source, says so in one line.
"""

#: The interface version of ``_wire.c`` this checkout's Python layer is written for.
WIRE_VERSION = 2

try:
    from links.negotiation import _wire as wire
except ImportError as error:  # (a fresh clone before `make setup`, or a Python the extension was not built for)
    raise ImportError("links.negotiation._wire, the negotiation codec's C layer, is not built for this Python: "
                      "run `make setup` (or `pip install -e .`)") from error
if getattr(wire, "VERSION", None) != WIRE_VERSION:
    raise ImportError(f"links.negotiation._wire is built from another source (interface version "
                      f"{getattr(wire, 'VERSION', 'unknown')}, this checkout needs {WIRE_VERSION}): run `make setup`")

__all__ = ["wire", "WIRE_VERSION"]
