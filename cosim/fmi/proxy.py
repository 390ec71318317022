"""An FMU instance in a child process: a native crash or a hang of the FMU cannot take the master with it.

OSP's proxy-fmu does this for libcosim, FMPy's ``fmpy.fmucontainer`` / remoting
for 32-bit binaries: the FMU's shared library is loaded in a separate process and
the master talks to it over a socket. :class:`ProxyFMUInstance` is an
:class:`~cosim.fmi.fmu.FMUInstance` (same variables, blocks, lifecycle, errors)
whose FMI calls run in a child process (``python -m cosim.fmi.proxy FD``) that
holds the real :class:`~cosim.fmi.fmu.FMUInstance`:

- a segfault, an ``abort()``, an ``exit()`` inside the FMU, or a library that
  cannot be mapped (a truncated ``.so``: SIGBUS at load) ends the CHILD; the
  parent raises :class:`~cosim.errors.FMUError` naming the instance, the FMU
  file, the call and how the process ended (``killed by SIGSEGV (Segmentation
  fault)``, ``exited with status 3``), and the master keeps what it recorded;
- a call that never returns (a hanging ``doStep``) leaves the parent waiting in
  a socket read, where a signal handler runs: the first SIGINT / SIGTERM of
  :mod:`cosim.loop.shutdown` (or a campaign's run timeout) raises there, the
  child is killed, and the run's record is written; a process whose handlers
  only set a flag registers it with :func:`set_stop_check`;
- the child ignores SIGINT and SIGTERM (the parent decides) and dies with the parent
  (``PR_SET_PDEATHSIG``, and it exits when the socket closes).

Protocol
--------
A ``socketpair``; every message is a header ``<BI`` (operation or reply status,
payload length) and its payload. The hot calls are fixed binary layouts:
``DO_STEP`` ``<qq`` (t, h in ns); ``READ`` ``<I`` (block id), answered with the
block's raw value buffer; ``WRITE`` ``<I`` + the raw buffer (Strings and Binaries:
``<I``-length-prefixed items). A WRITE is not answered: a failed write is
reported as the reply to the next call (its message still names the
variables), so a step costs one round trip per read and per ``doStep``. The
rare calls (open, define a block, set by name, enter initialization) carry a
pickled tuple, read only by the child, from its own parent. The replies are
``OK`` with the payload or ``ERROR`` with the child's one-line FMUError text.
The cost per step against an in-process instance is measured in docs/fmi.md.
"""

from __future__ import annotations

import os
import pickle
import select
import signal
import socket
import struct
import subprocess
import sys
from pathlib import Path
from collections.abc import Callable
from typing import Any

from cosim.clock import to_s
from cosim.errors import FMUError
from cosim.fmi.fmu import FMUInstance, log_fmu_messages
from cosim.fmi.variables import STRING, VariableBlock

HEADER = struct.Struct("<BI")
BLOCK_ID = struct.Struct("<I")
STEP = struct.Struct("<qq")
ITEM = struct.Struct("<I")

OPEN, BLOCK, READ, WRITE, SET, ENTER_INIT, EXIT_INIT, DO_STEP, TERMINATE, FREE = range(1, 11)
OK, ERROR = 0, 1
#: Bytes read at once for a reply (a larger reply takes more reads).
REPLY_BUFFER = 1 << 16
#: How long closing waits for the child to free the instance before it is killed [s].
CLOSE_TIMEOUT_S = 5.0
#: How often a wait for the child asks the stop check (:func:`set_stop_check`) [s].
STOP_POLL_S = 0.1
#: Isolation modes of an FMU instance (``System.add_fmu``).
IN_PROCESS, PROCESS = "in_process", "process"
ISOLATIONS = (IN_PROCESS, PROCESS)


_stop_check: Callable[[], bool] | None = None


def set_stop_check(check: Callable[[], bool] | None) -> Callable[[], bool] | None:
    """Make every wait for an FMU's process also end when ``check()`` says so; returns the previous check.

    For a process whose signal handlers only set a flag (the HIL emulators'):
    a signal handler that raises needs none. While a call waits, ``check`` is
    asked every :data:`STOP_POLL_S`; once it is true, the child is killed and
    the call raises :class:`~cosim.errors.FMUError` (``... stopped: a stop was
    asked for while the FMU was in doStep``). A call that answers is never cut.
    """
    global _stop_check
    previous, _stop_check = _stop_check, check
    return previous


class _StopAsked(Exception):
    """The stop check said stop while a call was waiting for the child."""


class ProxyFMUInstance(FMUInstance):
    """An :class:`~cosim.fmi.fmu.FMUInstance` whose FMU lives in a child process (see the module docstring).

    Parameters
    ----------
    path : str or pathlib.Path
        The ``.fmu`` file.
    instance_name : str, optional
        Name of the instance (default: the model identifier); used in messages.
    logging_on : bool
        Ask the FMU for debug logging (the child's ``cosim.fmi.fmu`` logger).

    Raises
    ------
    FMUError
        The file is not a usable co-simulation FMU, cannot be instantiated, or
        loading its binary ended the child process (the message says how).
    """

    def __init__(self, path: str | Path, instance_name: str | None = None, logging_on: bool = False,
                 log_calls: bool = False) -> None:
        self._describe(path, instance_name)  # (the child loads the binary; the description is read here)
        self._terminated = False
        self._initialized = False
        self._in_initialization = False
        self._deferred_start_values: dict[str, Any] = {}
        self._time_ns = 0
        self._blocks = 0
        self._broken: str | None = None
        self._fmu = self  # (FMUInstance.terminate tests it; closing sets it to None)
        self._start_child()
        try:
            self._call(OPEN, pickle.dumps((str(self.path.resolve()), self.name, logging_on, log_calls)), "loading the FMU")
        except BaseException:
            self.close()
            raise

    # ------------------------------------------------------------ the child

    def _start_child(self) -> None:
        parent_end, child_end = socket.socketpair(socket.AF_UNIX, socket.SOCK_STREAM)
        try:
            self._process = subprocess.Popen(
                [sys.executable, "-m", "cosim.fmi.proxy", str(child_end.fileno())],
                pass_fds=(child_end.fileno(),), stdin=subprocess.DEVNULL, close_fds=True)
        except OSError as error:
            parent_end.close()
            raise FMUError(f"{self.path}: cannot start the FMU's process: {error}") from None
        finally:
            child_end.close()
        self._socket = parent_end
        self._header = bytearray(HEADER.size)
        self._buffer = bytearray(REPLY_BUFFER)

    def _receive_exactly(self, view: memoryview) -> bool:
        """Fill ``view`` from the socket; False at end of stream (the child is gone)."""
        while view:
            count = self._socket.recv_into(view)
            if count == 0:
                return False
            view = view[count:]
        return True

    def _send(self, operation: int, payload: bytes) -> None:
        self._socket.sendall(HEADER.pack(operation, len(payload)) + payload)

    def _call(self, operation: int, payload: bytes, action: str, time_ns: int | None = None) -> bytes:
        """Send one request and wait for its reply; an ERROR reply, a dead child or an interruption raise."""
        self._check_usable(action, time_ns)
        try:
            self._send(operation, payload)
            status, reply = self._receive_reply()
        except (OSError, EOFError):  # the child is gone
            raise self._died(action, time_ns) from None
        except _StopAsked:
            self._broken = f"a stop was asked for during {action}"
            self._kill()
            raise FMUError(f"{self._owner()}: {action}{_when(time_ns)} stopped: a stop was asked for while the FMU "
                           "was in the call (its process was killed)") from None
        except BaseException:  # a signal (Ctrl-C, SIGTERM, a run timeout) while the FMU works: stop it
            self._broken = f"{action} was interrupted"
            self._kill()
            raise
        if status == ERROR:
            raise FMUError(reply.decode("utf-8", errors="replace"))
        return reply

    def _receive_reply(self) -> tuple[int, bytes]:
        """One reply: (status, payload); most arrive in one read (EOFError: the child is gone)."""
        check = _stop_check
        if check is not None:
            while not select.select([self._socket], [], [], STOP_POLL_S)[0]:
                if check():
                    raise _StopAsked
        count = self._socket.recv_into(self._buffer)
        while count < HEADER.size:
            more = self._socket.recv_into(memoryview(self._buffer)[count:])
            if more == 0:
                raise EOFError
            count += more
        status, length = HEADER.unpack_from(self._buffer)
        end = HEADER.size + length
        if count >= end:
            return status, bytes(self._buffer[HEADER.size:end])
        reply = bytearray(length)
        reply[:count - HEADER.size] = self._buffer[HEADER.size:count]
        if not self._receive_exactly(memoryview(reply)[count - HEADER.size:]):
            raise EOFError
        return status, bytes(reply)

    def _check_usable(self, action: str, time_ns: int | None) -> None:
        if self._broken is not None:
            raise FMUError(f"{self._owner()}: {action}{_when(time_ns)} refused: the FMU's process was stopped "
                           f"({self._broken})")
        if self._fmu is None:
            raise FMUError(f"{self._owner()}: {action}{_when(time_ns)} refused: the instance was closed")

    def _died(self, action: str, time_ns: int | None) -> FMUError:
        """The error of a call whose child process ended; the child is reaped."""
        try:
            code = self._process.wait(timeout=CLOSE_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            self._kill()
            code = self._process.returncode
        how = describe_exit(code)
        self._broken = f"it {how} during {action}"
        return FMUError(f"{self._owner()}: {action}{_when(time_ns)} failed: the FMU's process {how}")

    def _kill(self) -> None:
        if self._process.poll() is None:
            self._process.kill()
        try:
            self._process.wait(timeout=CLOSE_TIMEOUT_S)
        except subprocess.TimeoutExpired:  # pragma: no cover - SIGKILL does not wait for the FMU
            pass

    @property
    def pid(self) -> int:
        """The child process's id."""
        return self._process.pid

    # ------------------------------------------------------------ variables

    def _bind(self, block: VariableBlock) -> None:
        """Define the block in the child (same names, same buffer layout) and route its calls there."""
        block_id = self._blocks
        self._blocks += 1
        self._call(BLOCK, pickle.dumps((block_id, list(block.names))), f"resolving {', '.join(block.names)}")
        prefix = BLOCK_ID.pack(block_id)
        block.get = lambda: self._read_block(prefix, block)
        block.set = lambda: self._send_write(prefix, block)

    def _read_block(self, prefix: bytes, block: VariableBlock) -> None:
        reply = self._call(READ, prefix, f"reading {', '.join(block.names)}", self._time_ns)
        unpack_values(block, reply)

    def _send_write(self, prefix: bytes, block: VariableBlock) -> None:
        action = f"setting {', '.join(block.names)}"
        self._check_usable(action, self._time_ns)
        try:
            self._send(WRITE, prefix + pack_values(block))
        except OSError:
            raise self._died(action, self._time_ns) from None
        except BaseException:  # a signal mid-message: the stream is no longer in step
            self._broken = f"{action} was interrupted"
            self._kill()
            raise

    def read(self, block: VariableBlock):
        """Fill ``block.values`` from the FMU and return it (no copy)."""
        if block.size:
            block.get()
        return block.values

    def write(self, block: VariableBlock) -> None:
        """Send ``block.values`` to the FMU (a refusal is raised by the next call)."""
        if block.size:
            block.set()

    def set(self, name: str, value: Any) -> None:
        """Set one variable by name, of any type (slow path; converted and checked in the child)."""
        self.variable(name)
        self._call(SET, pickle.dumps((name, value)), f"setting {name}", self._time_ns)

    # ------------------------------------------------------------ lifecycle

    def enter_initialization_mode(self, start_ns: int = 0, stop_ns: int | None = None,
                                  tolerance: float | None = None) -> None:
        """Start initialization at ``start_ns``; deferred start values are set (see FMUInstance)."""
        self._call(ENTER_INIT, pickle.dumps((start_ns, stop_ns, tolerance)), "initialization", start_ns)
        self._time_ns = start_ns
        self._in_initialization = True
        deferred, self._deferred_start_values = self._deferred_start_values, {}
        for name, value in deferred.items():
            self.set(name, value)

    def exit_initialization_mode(self) -> None:
        """End initialization: the FMU computes its initial outputs."""
        self._call(EXIT_INIT, b"", "initialization", self._time_ns)
        self._in_initialization = False
        self._initialized = True

    def fmi2_step_call(self) -> None:
        """None: the FMU's doStep runs in the child process, not at an address of this one (the master steps it in Python)."""
        return None

    def do_step(self, t_ns: int, h_ns: int) -> bool:
        """Advance from ``t_ns`` by ``h_ns`` [ns] in the child (FMUError if the FMU refused or its process died).

        Returns whether the FMU asked to end the simulation (:meth:`FMUInstance.do_step`); the reply
        then carries the time the instance stands at.
        """
        reply = self._call(DO_STEP, STEP.pack(t_ns, h_ns), "doStep", t_ns)
        if reply:
            self._time_ns = STEP.unpack(reply)[0]
            return True
        self._time_ns = t_ns + h_ns
        return False

    def terminate(self) -> None:
        """End the simulation of this instance (idempotent; nothing to do once the process is gone)."""
        if self._terminated or self._fmu is None or self._broken is not None:
            return
        self._terminated = True
        if self._initialized:
            self._call(TERMINATE, b"", "terminate", self._time_ns)

    def close(self) -> None:
        """Free the instance and end the child (killed if it does not end within :data:`CLOSE_TIMEOUT_S`)."""
        if self._fmu is None:
            return
        self._fmu = None
        try:
            if self._broken is None and self._process.poll() is None:
                self._socket.settimeout(CLOSE_TIMEOUT_S)
                try:
                    self._send(FREE, b"")
                    self._receive_exactly(memoryview(self._header))
                except OSError:
                    pass
                try:
                    self._process.wait(timeout=CLOSE_TIMEOUT_S)
                except subprocess.TimeoutExpired:
                    pass
        finally:
            self._kill()
            self._socket.close()

    def __repr__(self) -> str:
        return f"ProxyFMUInstance({str(self.path)!r}, {self.name!r}, fmi={self.fmi_version})"


def open_instance(path: str | Path, instance_name: str | None = None, logging_on: bool = False,
                  isolation: str = IN_PROCESS, log_calls: bool = False) -> FMUInstance:
    """An :class:`~cosim.fmi.fmu.FMUInstance` in this process, or a :class:`ProxyFMUInstance` (``"process"``).

    Raises
    ------
    FMUError
        Unknown ``isolation``, or the FMU cannot be loaded (see the classes).
    """
    if isolation == IN_PROCESS:
        return FMUInstance(path, instance_name, logging_on, log_calls)
    if isolation == PROCESS:
        return ProxyFMUInstance(path, instance_name, logging_on, log_calls)
    raise FMUError(f"FMU isolation must be one of {', '.join(ISOLATIONS)}, got {isolation!r}")


def check_loads(path: str | Path) -> str | None:
    """Load and instantiate an FMU in a child process and free it: None if that works, else why not.

    What :class:`FMUInstance` does at load (extract, ``dlopen``, instantiate),
    without risking this process: a binary that segfaults or cannot be mapped
    (SIGBUS) is reported, not suffered.
    """
    try:
        ProxyFMUInstance(path).close()
    except FMUError as error:
        return str(error)
    return None


def describe_exit(code: int | None) -> str:
    """How a child process ended, in words: ``killed by SIGSEGV (Segmentation fault)``, ``exited with status 3``."""
    if code is None:
        return "did not end"
    if code < 0:
        try:
            name = signal.Signals(-code).name
        except ValueError:
            name = f"signal {-code}"
        return f"was killed by {name} ({signal.strsignal(-code) or 'unknown signal'})"
    return f"exited with status {code}"


def _when(time_ns: int | None) -> str:
    return f" at t = {to_s(time_ns):.9g} s" if time_ns is not None else ""


# ---------------------------------------------------------------- value buffers


def pack_values(block: VariableBlock) -> bytes:
    """A block's values as bytes: the raw C buffer for numbers and Booleans, length-prefixed items for text."""
    if not block.text:
        return bytes(memoryview(block.c_values).cast("B"))
    items = [str(v).encode("utf-8") if block.type.category == STRING else bytes(v) for v in block.values]
    return b"".join(ITEM.pack(len(item)) + item for item in items)


def unpack_values(block: VariableBlock, data: bytes) -> None:
    """The inverse of :func:`pack_values`, into ``block.values`` (numbers: into the C buffer the values view)."""
    if not block.text:
        memoryview(block.c_values).cast("B")[:] = data
        return
    items, offset = [], 0
    while offset < len(data):
        (size,) = ITEM.unpack_from(data, offset)
        offset += ITEM.size
        items.append(data[offset:offset + size])
        offset += size
    block.values[:] = [item.decode("utf-8", errors="replace") for item in items] if block.type.category == STRING \
        else items


# ---------------------------------------------------------------- the child's side


class _Server:
    """The child's loop: one real FMUInstance, the parent's requests on a socket."""

    def __init__(self, connection: socket.socket) -> None:
        self.connection = connection
        self.instance: FMUInstance | None = None
        self.blocks: dict[int, VariableBlock] = {}
        self.pending_error: str | None = None  # a failed WRITE, reported as the next reply

    def _messages(self):
        """The parent's messages as ``(operation, payload)``, several per read when they arrive together."""
        pending = bytearray()
        buffer = bytearray(REPLY_BUFFER)
        while True:
            count = self.connection.recv_into(buffer)
            if count == 0:
                return
            pending += memoryview(buffer)[:count]
            offset = 0
            while len(pending) - offset >= HEADER.size:
                operation, length = HEADER.unpack_from(pending, offset)
                end = offset + HEADER.size + length
                if len(pending) < end:
                    break
                yield operation, bytes(pending[offset + HEADER.size:end])
                offset = end
            del pending[:offset]

    def serve(self) -> None:
        for operation, payload in self._messages():
            if operation == WRITE:
                self._write(payload)
                continue
            try:
                if self.pending_error is not None:
                    raise FMUError(self.pending_error)
                reply = self._dispatch(operation, payload)
            except FMUError as error:
                self.pending_error = None
                self._reply(ERROR, str(error).encode("utf-8"))
                continue
            except Exception as error:  # noqa: BLE001 - any failure goes back to the parent as one line
                owner = self.instance.name if self.instance is not None else "FMU"
                self._reply(ERROR, f"{owner}: {type(error).__name__}: {error}".encode("utf-8"))
                continue
            self._reply(OK, reply)
            if operation == FREE:
                return

    def _reply(self, status: int, payload: bytes) -> None:
        self.connection.sendall(HEADER.pack(status, len(payload)) + payload)

    def _write(self, payload: bytes) -> None:
        (block_id,) = BLOCK_ID.unpack_from(payload)
        block = self.blocks[block_id]
        try:
            unpack_values(block, payload[BLOCK_ID.size:])
            self.instance.write(block)
        except FMUError as error:
            self.pending_error = self.pending_error or str(error)

    def _dispatch(self, operation: int, payload: bytes) -> bytes:
        instance = self.instance
        if operation == OPEN:
            path, name, logging_on, log_calls = pickle.loads(payload)
            if logging_on:
                log_fmu_messages()  # (to this process's stderr, which is the parent's)
            self.instance = FMUInstance(path, name, logging_on, log_calls)
        elif operation == BLOCK:
            block_id, names = pickle.loads(payload)
            self.blocks[block_id] = instance.block(names)
        elif operation == READ:
            block = self.blocks[BLOCK_ID.unpack(payload)[0]]
            instance.read(block)
            return pack_values(block)
        elif operation == SET:
            instance.set(*pickle.loads(payload))
        elif operation == ENTER_INIT:
            instance.enter_initialization_mode(*pickle.loads(payload))
        elif operation == EXIT_INIT:
            instance.exit_initialization_mode()
        elif operation == DO_STEP:
            if instance.do_step(*STEP.unpack(payload)):  # the FMU asked to end: tell where it stands
                return STEP.pack(instance.time_ns, 0)
        elif operation == TERMINATE:
            instance.terminate()
        elif operation == FREE:
            if instance is not None:
                instance.close()
            self.instance = None
        else:
            raise FMUError(f"unknown proxy operation {operation}")
        return b""


def _die_with_parent() -> None:
    """Leave SIGINT / SIGTERM to the parent (a terminal's Ctrl-C reaches the whole group); die with it."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    try:
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except OSError:  # pragma: no cover - not Linux/glibc
        pass


def main(argv: list[str] | None = None) -> int:
    """``python -m cosim.fmi.proxy FD``: serve the FMU calls arriving on the inherited socket FD."""
    argv = sys.argv[1:] if argv is None else argv
    _die_with_parent()
    connection = socket.socket(fileno=int(argv[0]))
    server = _Server(connection)
    try:
        server.serve()
    finally:
        if server.instance is not None:
            server.instance.close()
        connection.close()
    return 0


if __name__ == "__main__":
    os._exit(main())


__all__ = ["IN_PROCESS", "ISOLATIONS", "PROCESS", "ProxyFMUInstance", "check_loads", "describe_exit",
           "open_instance", "set_stop_check"]
