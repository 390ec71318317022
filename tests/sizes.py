"""How many generated examples a fuzz test runs: a quick default, the full count with ``pytest --full``.

``make test`` runs the default counts; ``make test-all`` passes ``--full`` and
runs every fuzz test at its full count (10,000 hostile frames per decoder).
``tests/conftest.py`` sets :data:`FULL` from the option before any test module
is collected, so a count can be read when a test module is imported (for
hypothesis' ``max_examples``).
"""

from __future__ import annotations

#: True under ``pytest --full`` (set by ``tests/conftest.py``).
FULL = False


def examples(full: int, default: int) -> int:
    """``full`` under ``pytest --full``, else ``default``."""
    return full if FULL else default
