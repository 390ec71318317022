"""The negotiation codec's C layer, :mod:`links.negotiation._wire` (``setup.py`` builds it).

Imported here once, so that a checkout whose extension was not built says so in one line.
"""

try:
    from links.negotiation import _wire as wire
except ImportError as error:  # (a fresh clone before `make setup`, or a Python the extension was not built for)
    raise ImportError("links.negotiation._wire, the negotiation codec's C layer, is not built for this Python: "
                      "run `make setup` (or `pip install -e .`)") from error

__all__ = ["wire"]
