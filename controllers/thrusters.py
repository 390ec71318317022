"""Geometry and limits of the four horizontal vectored thrusters (BlueROV2-Heavy-like).

The ``Thrusters4`` FMU takes the same numbers as parameters (its FMI2.xml /
FMI3.xml defaults equal :data:`DEFAULT_GEOMETRY`; a test checks it), and the
allocation in :mod:`controllers.allocation` inverts this map.

Body frame: x forward, y starboard, yaw positive clockwise seen from above (NED).
Thruster ``i`` at ``(x_i, y_i)`` pushes along ``(cos a_i, sin a_i)``; its yaw
moment is ``x_i F_y - y_i F_x``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

THRUSTER_COUNT = 4


@dataclass(frozen=True)
class ThrusterGeometry:
    """Four horizontal thrusters at the corners, angled +-45 deg.

    Parameters
    ----------
    x, y : tuple of float
        Thruster positions in the body frame [m] (front-starboard, front-port,
        rear-starboard, rear-port).
    angle_deg : tuple of float
        Thrust direction of each thruster in the body frame [deg].
    max_forward_N, max_reverse_N : float
        Thrust at command +1 and at command -1 (magnitude) [N]; reverse is
        weaker, as on a T200.
    exponent : float
        Thrust curve ``F = F_max * sign(c) * |c|**exponent``.
    time_constant_s : float
        First-order lag of each thruster's thrust [s].
    """

    x: tuple[float, float, float, float] = (0.2, 0.2, -0.2, -0.2)
    y: tuple[float, float, float, float] = (0.15, -0.15, 0.15, -0.15)
    angle_deg: tuple[float, float, float, float] = (-45.0, 45.0, 45.0, -45.0)
    max_forward_N: float = 8.0
    max_reverse_N: float = 6.0
    exponent: float = 1.0
    time_constant_s: float = 0.03

    def matrix(self) -> np.ndarray:
        """The 3x4 map ``tau = B @ thrusts`` from thrusts [N] to (tau_X, tau_Y, tau_N)."""
        a = np.deg2rad(np.asarray(self.angle_deg))
        fx, fy = np.cos(a), np.sin(a)
        x, y = np.asarray(self.x), np.asarray(self.y)
        return np.vstack([fx, fy, x * fy - y * fx])

    def thrust(self, command: np.ndarray) -> np.ndarray:
        """Steady-state thrust [N] of normalized commands in [-1, 1] (saturated)."""
        c = np.clip(np.asarray(command, dtype=float), -1.0, 1.0)
        mag = np.abs(c) ** self.exponent
        return np.where(c >= 0, self.max_forward_N * mag, -self.max_reverse_N * mag)

    def command_for_thrust(self, thrust_N: np.ndarray) -> np.ndarray:
        """Normalized command in [-1, 1] whose steady-state thrust is ``thrust_N``.

        The inverse of :meth:`thrust`: ``c = sign(F) * (|F| / F_max)**(1/exponent)``
        with ``F_max`` = ``max_forward_N`` for ``F >= 0`` and ``max_reverse_N`` for
        ``F < 0``. Thrusts beyond a maximum give a command of magnitude 1.
        """
        f = np.asarray(thrust_N, dtype=float)
        limit = np.where(f >= 0, self.max_forward_N, self.max_reverse_N)
        ratio = np.minimum(np.abs(f) / limit, 1.0)
        return np.sign(f) * ratio ** (1.0 / self.exponent)


DEFAULT_GEOMETRY = ThrusterGeometry()
