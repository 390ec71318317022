"""ArduSub's ``MANUAL_CONTROL``: normalized pilot axes <-> the message's integer fields.

ArduSub conventions: ``x`` forward, ``y`` lateral (starboard +), ``r`` yaw
(clockwise +), each ``round(1000 * clip(a, -1, 1))`` for a normalized axis
``a`` (full stick = +-1); ``z = 500`` (neutral: no heave in the planar model);
``buttons = 0``. The decoder maps back ``a = clip(field / 1000, -1, 1)``.

What an axis means in force is the controller side's business (see
:class:`controllers.allocation.TauNormalization`); this module only puts axes
on the wire and takes them off.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

MANUAL_CONTROL_SCALE = 1000
MANUAL_CONTROL_Z_NEUTRAL = 500


@dataclass(frozen=True)
class ManualControlFields:
    """The MANUAL_CONTROL axes sent or received.

    ``saturated``: on the sending side, an axis was outside +-1 (full stick) and
    was clamped; on the receiving side, an axis was outside +-1000 and was clamped.
    """

    x: int
    y: int
    z: int
    r: int
    buttons: int = 0
    saturated: bool = False


NEUTRAL = ManualControlFields(x=0, y=0, z=MANUAL_CONTROL_Z_NEUTRAL, r=0)
"""Zero command: x = y = r = 0, z = 500, no buttons."""


def encode_axes(axes: Sequence[float] | np.ndarray) -> ManualControlFields:
    """MANUAL_CONTROL fields for normalized axes ``(x, y, r)`` (saturated to +-1000).

    Raises
    ------
    ValueError
        If ``axes`` is not three finite numbers (an integer field cannot hold a NaN).
    """
    normalized = np.asarray(axes, dtype=float)
    saturated = bool(np.any(np.abs(normalized) > 1.0))
    x, y, r = (int(v) for v in np.rint(np.clip(normalized, -1.0, 1.0) * MANUAL_CONTROL_SCALE))
    return ManualControlFields(x=x, y=y, z=MANUAL_CONTROL_Z_NEUTRAL, r=r, buttons=0, saturated=saturated)


def decode_axes(x: int, y: int, r: int) -> np.ndarray:
    """Normalized axes (3,) from received fields (out-of-range fields are clamped)."""
    return np.clip(np.array([x, y, r], dtype=float) / MANUAL_CONTROL_SCALE, -1.0, 1.0)


@dataclass(frozen=True)
class ManualControlSample:
    """A MANUAL_CONTROL received and decoded.

    Attributes
    ----------
    axes : numpy.ndarray, shape (3,)
        Normalized ``(x, y, r)`` in [-1, 1].
    fields : ManualControlFields
        The fields as received.
    source_system, target_system : int
        Sender's system id and the system the command is for.
    received_s : float
        ``time.monotonic()`` when it was read [s].
    """

    axes: np.ndarray
    fields: ManualControlFields
    source_system: int
    target_system: int
    received_s: float

    @classmethod
    def from_message(cls, message: Any, received_s: float) -> ManualControlSample:
        """Decode a received pymavlink ``MANUAL_CONTROL`` message."""
        out_of_range = any(abs(a) > MANUAL_CONTROL_SCALE for a in (message.x, message.y, message.r))
        fields = ManualControlFields(
            x=message.x, y=message.y, z=message.z, r=message.r, buttons=message.buttons, saturated=out_of_range
        )
        return cls(
            axes=decode_axes(message.x, message.y, message.r),
            fields=fields,
            source_system=message.get_srcSystem(),
            target_system=message.target,
            received_s=received_s,
        )
