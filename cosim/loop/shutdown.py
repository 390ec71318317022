"""One shutdown path for every command: how SIGINT and SIGTERM stop a run without losing what it recorded.

* The first signal asks for a clean stop. In ``raise`` mode (``cosim run``,
  ``cosim campaign``) it raises ``KeyboardInterrupt`` in the main thread, so a
  long solve or a sleep ends at once; the control loop records the run as
  interrupted and the command goes on to write everything. In ``flag`` mode
  (``cosim hil``) it only sets :attr:`Shutdown.requested`: the loop's watchdog
  stops before the next step and sends zero thrust first.
* Later signals never interrupt the writing of the results: they are counted;
  nor does a first one that arrives while the results are written
  (:meth:`Shutdown.protected`): the command then ends as interrupted.
* The third forces an exit (status 130) once the data is safe
  (:meth:`Shutdown.data_safe`): at once if it is already, else right after.

Use it as a context manager around the whole command; the previous handlers
come back on exit. Only the main thread can install signal handlers; elsewhere
(a test runner's thread) it does nothing.
"""

from __future__ import annotations

import contextlib
import signal
import threading

EXIT_SIGNAL = 130
FORCE_AFTER = 3
SIGNALS = (signal.SIGINT, signal.SIGTERM)


class Shutdown:
    """SIGINT/SIGTERM handling of one command (see the module docstring).

    Parameters
    ----------
    mode : {"raise", "flag"}
        What the first signal does.
    """

    def __init__(self, mode: str = "raise") -> None:
        if mode not in ("raise", "flag"):
            raise ValueError(f"Shutdown mode: 'raise' or 'flag', got {mode!r}")
        self.mode = mode
        self.signals: list[int] = []
        self._safe = False
        self._protected = False
        self._previous: dict = {}
        self._depth = 0  # (re-entrant: a command may hold it around a run that holds it too)

    @property
    def requested(self) -> bool:
        """Whether a stop was asked for."""
        return bool(self.signals)

    @property
    def first_signal(self) -> str | None:
        """The name of the signal that asked for the stop (``SIGINT``, ``SIGTERM``)."""
        return signal.Signals(self.signals[0]).name if self.signals else None

    def _handle(self, signum, frame) -> None:  # noqa: ARG002 - the signal module's signature
        self.signals.append(signum)
        if len(self.signals) >= FORCE_AFTER and self._safe:
            raise SystemExit(EXIT_SIGNAL)
        if len(self.signals) == 1 and self.mode == "raise" and not self._protected:
            raise KeyboardInterrupt

    def request(self, signum: int) -> None:
        """Ask for a stop as the signal ``signum`` would (e.g. SIGALRM of a run timeout, from its handler)."""
        self._handle(signum, None)

    @contextlib.contextmanager
    def protected(self):
        """While results are written: no signal raises (they are counted, the third exits after :meth:`data_safe`)."""
        self._protected = True
        try:
            yield
        finally:
            self._protected = False

    def data_safe(self) -> None:
        """Everything recorded is written: a third signal may now end the command at once."""
        self._safe = True
        if len(self.signals) >= FORCE_AFTER:
            raise SystemExit(EXIT_SIGNAL)

    def __enter__(self) -> Shutdown:
        if self._depth == 0 and threading.current_thread() is threading.main_thread():
            self._previous = {sig: signal.signal(sig, self._handle) for sig in SIGNALS}
        self._depth += 1
        return self

    def __exit__(self, *exc) -> None:
        self._depth -= 1
        if self._depth:
            return
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
        self._previous = {}
