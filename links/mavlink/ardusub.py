"""ArduSub over MAVLink: the ground-station side that drives a vehicle, and an emulator of the vehicle side.

ArduSub's conventions (ArduSub 4.x documentation and parameter list):

* **modes** are HEARTBEAT ``custom_mode`` numbers (:data:`ARDUSUB_MODES`;
  MANUAL is 19, pass-through of the pilot's axes to the thrusters); a mode is
  set with ``SET_MODE(target, MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mode)`` and
  confirmed by the vehicle's next HEARTBEAT;
* **arming** is ``COMMAND_LONG(MAV_CMD_COMPONENT_ARM_DISARM, param1 = 1 / 0)``,
  answered by ``COMMAND_ACK`` (a failed pre-arm check: not ACCEPTED, with a
  ``STATUSTEXT`` saying why); ``MAV_MODE_FLAG_SAFETY_ARMED`` in the HEARTBEAT
  confirms it;
* **pilot input** is ``MANUAL_CONTROL`` (x, y, r in -1000..1000, z 0..1000
  with 500 neutral), obeyed only from the ground station ``SYSID_MYGCS`` (255);
  without it for ``FS_PILOT_TIMEOUT`` (0.1-3 s) the pilot-input failsafe acts
  as ``FS_PILOT_INPUT`` says (0 disabled, 1 warn, 2 disarm);
* the **GCS failsafe** watches the ground station's HEARTBEAT (``FS_GCS_ENABLE``:
  0 disabled, 1 warn, 2 disarm, 3 depth hold, 4 surface);
* **streams** are asked for with ``MAV_CMD_SET_MESSAGE_INTERVAL``.

:class:`ArduSubLink` is the ground station for one vehicle (``cosim hil``
with ``actuation.mode: mavlink`` toward an autopilot). :class:`ArduSubEmulator`
is **an emulator**, not ArduSub: it implements the behaviour above that the
controller depends on (its pre-arm check is a GCS heartbeat; it models
MANUAL's pass-through only and holds neutral in every other mode) so the
ground-station side can be tested here without a vehicle.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from links.errors import BusError, LinkConfigError
from links.mavlink.endpoint import GCS_SYSTEM_ID, MAVLINK, MavlinkEndpoint
from links.mavlink.manual_control import decode_axes
from links.mavlink.telemetry import usable_state_message, vehicle_state

ARDUSUB_MODES = {0: "STABILIZE", 1: "ACRO", 2: "ALT_HOLD", 3: "AUTO", 4: "GUIDED", 7: "CIRCLE", 9: "SURFACE",
                 16: "POSHOLD", 19: "MANUAL", 20: "MOTOR_DETECT", 21: "SURFTRAK"}
MODE_MANUAL = 19
ARM_DISARM = MAVLINK.MAV_CMD_COMPONENT_ARM_DISARM  # 400
SET_MESSAGE_INTERVAL = MAVLINK.MAV_CMD_SET_MESSAGE_INTERVAL  # 511
FORCE_ARM_MAGIC = 21196
"""param2 of ARM_DISARM that skips the pre-arm checks (ArduPilot)."""
STATE_MESSAGES = {"ATTITUDE": MAVLINK.MAVLINK_MSG_ID_ATTITUDE, "LOCAL_POSITION_NED": MAVLINK.MAVLINK_MSG_ID_LOCAL_POSITION_NED}
RESULT_NAMES = {MAVLINK.MAV_RESULT_ACCEPTED: "ACCEPTED", MAVLINK.MAV_RESULT_TEMPORARILY_REJECTED: "TEMPORARILY_REJECTED",
                MAVLINK.MAV_RESULT_DENIED: "DENIED", MAVLINK.MAV_RESULT_UNSUPPORTED: "UNSUPPORTED",
                MAVLINK.MAV_RESULT_FAILED: "FAILED"}


def mode_name(mode: int) -> str:
    return ARDUSUB_MODES.get(int(mode), f"custom mode {mode}")


class ArduSubLink:
    """The ground station for one ArduSub vehicle: heartbeat, streams, mode, arming, MANUAL_CONTROL, its state.

    Parameters
    ----------
    endpoint : MavlinkEndpoint
        The connection to the vehicle (system 255, the ArduSub GCS id).
    name : str
        The vehicle, named in errors.
    log : callable
        Told the vehicle's STATUSTEXT and the protocol steps.
    clock : callable
        Monotonic seconds.
    system_id, component_id : int
        The vehicle's autopilot (ArduSub's ``SYSID_THISMAV``, and ``MAV_COMP_ID_AUTOPILOT1``). The link is
        bound to it: frames of any other system are ignored, another autopilot's HEARTBEAT is reported (once
        per system, :attr:`foreign_heartbeats`), and nothing is ever sent to another system, so a foreign
        autopilot on the port is never armed or driven. This binds by id only; anyone on the link can claim
        an id, and MAVLink 2 signing is what proves who sent a frame (``docs/hil.md``).
    """

    def __init__(self, endpoint: MavlinkEndpoint, name: str, log: Callable[[str], None] = lambda text: None,
                 clock: Callable[[], float] = time.monotonic, *, system_id: int = 1,
                 component_id: int = MAVLINK.MAV_COMP_ID_AUTOPILOT1) -> None:
        if not 1 <= int(system_id) <= 254:
            raise LinkConfigError(f"{name}: an autopilot's MAVLink system id must be in 1..254, got {system_id}")
        if not 1 <= int(component_id) <= 255:
            raise LinkConfigError(f"{name}: an autopilot's MAVLink component id must be in 1..255, got {component_id}")
        self.endpoint = endpoint
        self.name = name
        self.log = log
        self.clock = clock
        self.system_id = int(system_id)
        self.component_id = int(component_id)
        #: Set once the bound autopilot's HEARTBEAT arrived (``system_id``; ``None`` before).
        self.target_system: int | None = None
        #: HEARTBEATs of other autopilots heard on this port: (system, component) -> count.
        self.foreign_heartbeats: dict[tuple[int, int], int] = {}
        self.armed = False
        self.mode: int | None = None
        self.last_heartbeat_s: float | None = None
        self.last_state_s: float | None = None
        self.status_texts: list[str] = []
        self._position = self._attitude = None
        self.rejected_states = 0
        self._acks: dict[int, int] = {}

    @property
    def connection(self) -> str:
        return self.endpoint.connection_string

    # -- receiving ----------------------------------------------------------
    def poll(self, timeout_s: float = 0.0) -> int:
        """Read every message waiting (the first within ``timeout_s``); return how many."""
        count = 0
        while (message := self.endpoint.recv(timeout_s=timeout_s if count == 0 else 0.0)) is not None:
            self._handle(message)
            count += 1
        return count

    def _is_autopilot_heartbeat(self, message: Any) -> bool:
        return (message.get_type() == "HEARTBEAT" and message.type != MAVLINK.MAV_TYPE_GCS
                and message.autopilot != MAVLINK.MAV_AUTOPILOT_INVALID)

    def _foreign(self, message: Any) -> None:
        """A frame of another system, or another component's: ignored; another autopilot's HEARTBEAT reported once."""
        if not self._is_autopilot_heartbeat(message):
            return
        key = (message.get_srcSystem(), message.get_srcComponent())
        self.foreign_heartbeats[key] = self.foreign_heartbeats.get(key, 0) + 1
        if self.foreign_heartbeats[key] == 1 and key[0] != self.system_id:
            self.log(f"{self.name}: ignoring autopilot system {key[0]} (component {key[1]}) on {self.connection}: "
                     f"this vehicle is system {self.system_id} (actuation.mavlink.system_ids); "
                     "it is never armed or commanded")

    def _handle(self, message: Any) -> None:
        kind = message.get_type()
        if message.get_srcSystem() != self.system_id:
            self._foreign(message)
            return
        if kind in ("HEARTBEAT", "COMMAND_ACK") and message.get_srcComponent() != self.component_id:
            self._foreign(message)  # (a camera or gimbal of the vehicle: not its autopilot)
            return
        if not usable_state_message(message):
            self.rejected_states += 1  # (a non-finite position or attitude; the last good one stands)
            return
        if kind == "HEARTBEAT":
            if not self._is_autopilot_heartbeat(message):
                return
            self.target_system = self.system_id
            self.armed = bool(message.base_mode & MAVLINK.MAV_MODE_FLAG_SAFETY_ARMED)
            self.mode = int(message.custom_mode)
            self.last_heartbeat_s = self.clock()
        elif kind == "LOCAL_POSITION_NED":
            self._position, self.last_state_s = message, self.clock()
        elif kind == "ATTITUDE":
            self._attitude = message
        elif kind == "COMMAND_ACK":
            self._acks[int(message.command)] = int(message.result)
        elif kind == "STATUSTEXT":
            text = message.text if isinstance(message.text, str) else message.text.decode(errors="replace")
            self.status_texts.append(text.rstrip("\x00"))
            self.log(f"{self.name}: autopilot says {self.status_texts[-1]!r}")

    def state(self) -> np.ndarray | None:
        """x = [N, E, psi, u, v, r] from the autopilot's LOCAL_POSITION_NED and ATTITUDE (None before both)."""
        if self._position is None or self._attitude is None:
            return None
        return vehicle_state(self._position, self._attitude)

    # -- the start-up sequence ------------------------------------------------
    def wait_heartbeat(self, timeout_s: float) -> None:
        """Wait for the autopilot's HEARTBEAT (nothing is sent before it).

        Raises
        ------
        BusError
            Naming the connection, if none came within ``timeout_s``.
        """
        deadline = self.clock() + timeout_s
        while self.last_heartbeat_s is None:
            if self.clock() > deadline:
                if self.foreign_heartbeats:
                    heard = ", ".join(f"system {s} component {c}" for s, c in sorted(self.foreign_heartbeats))
                    raise BusError(f"{self.name}: no HEARTBEAT from autopilot system {self.system_id} component "
                                   f"{self.component_id} on {self.connection!r} within {timeout_s:g} s; heard only {heard}, "
                                   "which is refused (set actuation.mavlink.system_ids if that is this vehicle)")
                raise BusError(f"{self.name}: no HEARTBEAT from an autopilot on {self.connection!r} within {timeout_s:g} s "
                               "(actuation.mavlink.heartbeat_timeout_s); is the vehicle on and sending to this address?")
            self.poll(timeout_s=0.05)
        self.log(f"{self.name}: autopilot system {self.target_system} on {self.connection} "
                 f"({mode_name(self.mode)}, {'armed' if self.armed else 'disarmed'})")

    def request_streams(self, rate_hz: float) -> None:
        """Ask for ATTITUDE and LOCAL_POSITION_NED at ``rate_hz`` (MAV_CMD_SET_MESSAGE_INTERVAL)."""
        for message_id in STATE_MESSAGES.values():
            self._command(SET_MESSAGE_INTERVAL, float(message_id), 1e6 / rate_hz)

    def set_mode(self, mode: int, timeout_s: float) -> None:
        """SET_MODE to ``mode`` and wait for a HEARTBEAT that reports it.

        Raises
        ------
        BusError
            If the vehicle does not report the mode within ``timeout_s``.
        """
        message = self.endpoint.mav.set_mode_encode(self._bound(), MAVLINK.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, int(mode))
        self.endpoint.send(message)
        self._wait(lambda: self.mode == mode, timeout_s,
                   f"did not enter {mode_name(mode)} (still {mode_name(self.mode)})")

    def arm(self, timeout_s: float) -> None:
        """ARM_DISARM param1 = 1; wait for COMMAND_ACK ACCEPTED and an armed HEARTBEAT.

        Raises
        ------
        BusError
            With the result and the autopilot's STATUSTEXT if it refused.
        """
        self._acks.pop(ARM_DISARM, None)
        self._command(ARM_DISARM, 1.0)
        self._wait(lambda: ARM_DISARM in self._acks, timeout_s, "did not answer the arming command")
        result = self._acks[ARM_DISARM]
        if result != MAVLINK.MAV_RESULT_ACCEPTED:
            said = f"; it said {self.status_texts[-1]!r}" if self.status_texts else ""
            raise BusError(f"{self.name}: the autopilot on {self.connection!r} refused to arm "
                           f"({RESULT_NAMES.get(result, result)}){said}")
        self._wait(lambda: self.armed, timeout_s, "acknowledged arming but its HEARTBEAT does not say armed")

    def disarm(self, timeout_s: float = 1.0) -> bool:
        """Neutral MANUAL_CONTROL and ARM_DISARM param1 = 0; True once acknowledged and a HEARTBEAT says disarmed.

        Waits at most ``timeout_s`` (a stop must not hang on a vehicle that went away).
        """
        if self.target_system is None:
            return False
        self.endpoint.send_neutral(self.target_system)
        self._acks.pop(ARM_DISARM, None)
        self._command(ARM_DISARM, 0.0)
        deadline = self.clock() + timeout_s

        def confirmed() -> bool:
            return self._acks.get(ARM_DISARM) == MAVLINK.MAV_RESULT_ACCEPTED and not self.armed

        while not confirmed() and self.clock() < deadline:
            self.poll(timeout_s=0.02)
        return confirmed()

    def _command(self, command: int, param1: float = 0.0, param2: float = 0.0) -> None:
        message = self.endpoint.mav.command_long_encode(self._bound(), self.component_id, command, 0,
                                                        param1, param2, 0, 0, 0, 0, 0)
        self.endpoint.send(message)

    def _wait(self, done: Callable[[], bool], timeout_s: float, what: str) -> None:
        deadline = self.clock() + timeout_s
        while not done():
            if self.clock() > deadline:
                raise BusError(f"{self.name}: the autopilot on {self.connection!r} {what} within {timeout_s:g} s")
            self.poll(timeout_s=0.02)

    # -- commanding -----------------------------------------------------------
    def _bound(self) -> int:
        """The system every command goes to: the bound autopilot's, once its HEARTBEAT came (else a BusError)."""
        if self.target_system != self.system_id:
            raise BusError(f"{self.name}: no HEARTBEAT yet from autopilot system {self.system_id} on "
                           f"{self.connection!r}; nothing is sent before it")
        return self.system_id

    def send_axes(self, axes: np.ndarray) -> Any:
        """MANUAL_CONTROL for normalized (x, y, r), z neutral; the fields sent."""
        return self.endpoint.send_manual_control(axes, self._bound())

    def send_neutral(self) -> Any:
        return self.endpoint.send_neutral(self._bound())

    def send_gcs_heartbeat(self) -> None:
        self.endpoint.send_gcs_heartbeat()


# --------------------------------------------------------------------------- the vehicle side
@dataclass(frozen=True)
class ArduSubParameters:
    """The ArduSub parameters the emulator honours (names as in ArduSub)."""

    sysid_mygcs: int = GCS_SYSTEM_ID
    fs_pilot_input: int = 2
    """0 disabled, 1 warn only, 2 disarm."""
    fs_pilot_timeout_s: float = 3.0
    fs_gcs_enable: int = 2
    """0 disabled, 1 warn only, 2 disarm (3 depth hold, 4 surface: not modelled, treated as warn)."""
    fs_gcs_timeout_s: float = 5.0
    initial_mode: int = 0
    stream_rate_hz: float = 4.0
    """ATTITUDE and LOCAL_POSITION_NED rate until a SET_MESSAGE_INTERVAL asks for another."""

    def check(self) -> ArduSubParameters:
        """Raise :class:`~links.errors.LinkConfigError` on a value ArduSub would not take."""
        if self.fs_pilot_input not in (0, 1, 2):
            raise LinkConfigError(f"FS_PILOT_INPUT must be 0, 1 or 2, got {self.fs_pilot_input}")
        if not 0.1 <= self.fs_pilot_timeout_s <= 3.0:
            raise LinkConfigError(f"FS_PILOT_TIMEOUT must be in 0.1..3 s, got {self.fs_pilot_timeout_s}")
        if self.initial_mode not in ARDUSUB_MODES:
            raise LinkConfigError(f"initial mode {self.initial_mode} is not an ArduSub mode ({ARDUSUB_MODES})")
        return self


class ArduSubEmulator:
    """An emulator of one ArduSub vehicle's MAVLink behaviour (see the module docstring; not ArduSub).

    Parameters
    ----------
    endpoint : MavlinkEndpoint
        Its connection to the ground station (source system = SYSID_THISMAV).
    parameters : ArduSubParameters
        Failsafes, GCS id, start mode, default stream rate.
    clock : callable
        Monotonic seconds (injected in tests).
    """

    def __init__(self, endpoint: MavlinkEndpoint, parameters: ArduSubParameters = ArduSubParameters(),
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.endpoint = endpoint
        self.p = parameters.check()
        self.clock = clock
        self.armed = False
        self.mode = parameters.initial_mode
        self.axes = np.zeros(3)
        self.last_pilot_input_s: float | None = None
        self.last_gcs_heartbeat_s: float | None = None
        self.pilot_failsafe = self.gcs_failsafe = False
        self.events: list[str] = []
        period = 1.0 / parameters.stream_rate_hz
        self._stream_period_s = {name: period for name in STATE_MESSAGES}
        self._next_due_s = {"HEARTBEAT": 0.0, **{name: 0.0 for name in STATE_MESSAGES}}

    # -- what it receives -----------------------------------------------------
    def poll(self) -> None:
        """Handle every message waiting on the connection."""
        while (message := self.endpoint.recv(timeout_s=0.0)) is not None:
            self.handle(message)

    def handle(self, message: Any) -> None:
        """One message from the ground station (anything not from SYSID_MYGCS is ignored, as ArduSub does)."""
        if message.get_srcSystem() != self.p.sysid_mygcs:
            return
        kind = message.get_type()
        if kind == "HEARTBEAT":
            self.last_gcs_heartbeat_s = self.clock()
            self.gcs_failsafe = False
        elif kind == "MANUAL_CONTROL" and message.target == self.endpoint.source_system:
            self.last_pilot_input_s = self.clock()
            self.pilot_failsafe = False
            self.axes = decode_axes(message.x, message.y, message.r)
        elif kind == "SET_MODE" and message.target_system == self.endpoint.source_system:
            self._set_mode(int(message.custom_mode))
        elif kind == "COMMAND_LONG" and message.target_system == self.endpoint.source_system:
            self._command(message)

    def _set_mode(self, mode: int) -> None:
        if mode not in ARDUSUB_MODES:
            self._ack(MAVLINK.MAVLINK_MSG_ID_SET_MODE, MAVLINK.MAV_RESULT_DENIED)
            self._text(f"Unknown mode {mode}")
            return
        self.mode = mode
        self._ack(MAVLINK.MAVLINK_MSG_ID_SET_MODE, MAVLINK.MAV_RESULT_ACCEPTED)
        self._event(f"mode {mode_name(mode)}")
        self._next_due_s["HEARTBEAT"] = 0.0  # report the new mode at once

    def _command(self, message: Any) -> None:
        if message.command == ARM_DISARM:
            self._arm_disarm(arm=message.param1 > 0.5, force=int(message.param2) == FORCE_ARM_MAGIC)
        elif message.command == SET_MESSAGE_INTERVAL:
            name = next((n for n, i in STATE_MESSAGES.items() if i == int(message.param1)), None)
            if name is None or message.param2 <= 0:
                self._ack(SET_MESSAGE_INTERVAL, MAVLINK.MAV_RESULT_UNSUPPORTED)
                return
            self._stream_period_s[name] = message.param2 / 1e6
            self._ack(SET_MESSAGE_INTERVAL, MAVLINK.MAV_RESULT_ACCEPTED)
        else:
            self._ack(int(message.command), MAVLINK.MAV_RESULT_UNSUPPORTED)

    def _arm_disarm(self, arm: bool, force: bool) -> None:
        if not arm:
            self._disarm("disarmed by the ground station")
            self._ack(ARM_DISARM, MAVLINK.MAV_RESULT_ACCEPTED)
            return
        now = self.clock()
        if not force and (self.last_gcs_heartbeat_s is None or now - self.last_gcs_heartbeat_s > self.p.fs_gcs_timeout_s):
            self._text("PreArm: no GCS heartbeat")
            self._ack(ARM_DISARM, MAVLINK.MAV_RESULT_FAILED)
            return
        self.armed = True
        self.last_pilot_input_s = now  # the pilot-input failsafe counts from arming
        self._ack(ARM_DISARM, MAVLINK.MAV_RESULT_ACCEPTED)
        self._event("armed")
        self._next_due_s["HEARTBEAT"] = 0.0

    def _disarm(self, why: str) -> None:
        if self.armed:
            self.armed = False
            self._event(f"disarmed: {why}")
            self._next_due_s["HEARTBEAT"] = 0.0
        self.axes = np.zeros(3)

    # -- its own rhythm ---------------------------------------------------------
    def check_failsafes(self) -> None:
        """ArduSub's pilot-input and GCS failsafes (act once per loss, while armed)."""
        now = self.clock()
        if self.armed and self.p.fs_pilot_input and not self.pilot_failsafe and \
                now - (self.last_pilot_input_s or now) > self.p.fs_pilot_timeout_s:
            self.pilot_failsafe = True
            self.axes = np.zeros(3)
            self._text("Lost manual control")
            if self.p.fs_pilot_input == 2:
                self._disarm(f"pilot-input failsafe (no MANUAL_CONTROL for {self.p.fs_pilot_timeout_s:g} s)")
        if self.armed and self.p.fs_gcs_enable and not self.gcs_failsafe and \
                now - (self.last_gcs_heartbeat_s or now) > self.p.fs_gcs_timeout_s:
            self.gcs_failsafe = True
            self._text("Lost GCS heartbeat")
            if self.p.fs_gcs_enable == 2:
                self._disarm(f"GCS failsafe (no GCS HEARTBEAT for {self.p.fs_gcs_timeout_s:g} s)")

    def pilot_axes(self) -> np.ndarray:
        """What MANUAL passes to the thrusters: the last pilot axes when armed in MANUAL, else neutral."""
        return self.axes.copy() if self.armed and self.mode == MODE_MANUAL else np.zeros(3)

    def send_due(self, time_boot_ms: int, x: np.ndarray) -> None:
        """HEARTBEAT at 1 Hz and the state streams at their intervals, from the vehicle state ``x``."""
        now = self.clock()
        if now >= self._next_due_s["HEARTBEAT"]:
            self._heartbeat()
            self._next_due_s["HEARTBEAT"] = now + 1.0
        for name in STATE_MESSAGES:
            if now >= self._next_due_s[name]:
                if name == "ATTITUDE":
                    self.endpoint.send_attitude(time_boot_ms, x[:3], x[3:])
                else:
                    self.endpoint.send_local_position_ned(time_boot_ms, x[:3], x[3:])
                self._next_due_s[name] = max(self._next_due_s[name] + self._stream_period_s[name], now)

    def _heartbeat(self) -> None:
        base = MAVLINK.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | MAVLINK.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
        if self.armed:
            base |= MAVLINK.MAV_MODE_FLAG_SAFETY_ARMED
        state = MAVLINK.MAV_STATE_ACTIVE if self.armed else MAVLINK.MAV_STATE_STANDBY
        self.endpoint.send(self.endpoint.mav.heartbeat_encode(MAVLINK.MAV_TYPE_SUBMARINE, MAVLINK.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                                              base, self.mode, state))

    def _ack(self, command: int, result: int) -> None:
        self.endpoint.send(self.endpoint.mav.command_ack_encode(command, result))

    def _text(self, text: str) -> None:
        self.endpoint.send(self.endpoint.mav.statustext_encode(MAVLINK.MAV_SEVERITY_WARNING, text.encode()[:50]))
        self._event(text)

    def _event(self, text: str) -> None:
        self.events.append(text)
