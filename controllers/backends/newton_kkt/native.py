"""The Newton loop's C layer, :mod:`controllers.backends.newton_kkt._loop` (``setup.py`` builds it).

Imported here once, so that a checkout whose extension was not built, or was built from
an older source, says so in one line.
"""

#: The interface version of ``_loop.c`` this checkout's Python layer is written for.
LOOP_VERSION = 1

try:
    from controllers.backends.newton_kkt import _loop as loop
except ImportError as error:  # (a fresh clone before `make setup`, or a Python the extension was not built for)
    raise ImportError("controllers.backends.newton_kkt._loop, the Newton loop's C layer, is not built for this "
                      "Python: run `make setup` (or `pip install -e .`)") from error
if getattr(loop, "VERSION", None) != LOOP_VERSION:
    raise ImportError(f"controllers.backends.newton_kkt._loop is built from another source (interface version "
                      f"{getattr(loop, 'VERSION', 'unknown')}, this checkout needs {LOOP_VERSION}): run `make setup`")

__all__ = ["loop", "LOOP_VERSION"]
