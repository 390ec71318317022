"""Thrust allocation: generalized force ``tau`` -> four normalized thruster commands.

The map from thrusts to forces is the 3x4 matrix ``B`` of
:meth:`controllers.thrusters.ThrusterGeometry.matrix`; the thrust of a normalized
command is :meth:`~controllers.thrusters.ThrusterGeometry.thrust` (asymmetric
forward/reverse maxima, exponent). :class:`ThrustAllocator` inverts both.

Method (exact, closed form, no iterative solver)
------------------------------------------------
With four thrusters and three degrees of freedom, ``B`` has a one-dimensional
null space spanned by a unit vector ``n``. Every thrust vector that produces
``s * tau`` is

.. math:: f(s, z) = s\\, B^+ \\tau + z\\, n ,

where ``B^+ tau`` is the minimum-norm (pseudo-inverse) solution and ``n`` is
orthogonal to it, so ``|f|^2 = s^2 |B^+ tau|^2 + z^2``. Each thruster has the box
``-F_rev <= f_i <= F_fwd`` (asymmetric limits). The allocator

1. returns the pseudo-inverse thrusts when they are inside the box (the common
   case, and every ``|tau| <= [5, 5, 1.5]`` with the default geometry);
2. otherwise, if some null-space component ``z`` makes ``f(1, z)`` feasible,
   returns the feasible ``z`` of smallest magnitude (the minimum-norm *feasible*
   thrusts: the feasible ``z`` form an interval, the answer is 0 clipped to it);
3. otherwise scales ``tau`` down, keeping its direction, to the largest feasible
   multiple ``s* in (0, 1)``: the two-variable LP ``max s`` over ``(s, z)``. Each
   thruster row bounds ``z`` by an affine function of ``s`` from below and above;
   the interval is non-empty iff every lower bound is below every upper bound,
   which gives one linear inequality in ``s`` per (lower, upper) pair, so ``s*`` is
   the minimum of at most 16 ratios (rows with ``n_i = 0`` bound ``s`` directly).
   At ``s*`` at least one thruster is at its limit.

Using the null space matters because the limits are asymmetric: the feasible
set is not symmetric about the pseudo-inverse solution, so some forces that
saturate the minimum-norm thrusts are still reachable. The result is then passed
through the inverse thrust curve
:meth:`~controllers.thrusters.ThrusterGeometry.command_for_thrust`.

:func:`checked_tau` is the one check that a tau is three finite numbers; it
guards the allocation and :class:`TauNormalization`, which turns tau into the
normalized pilot axes (``tau / tau_max``) of ArduSub-style commands and back.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from controllers.errors import ControllerConfigError
from controllers.thrusters import DEFAULT_GEOMETRY, THRUSTER_COUNT, ThrusterGeometry

_RELATIVE_TOLERANCE = 1e-12


def checked_tau(tau: np.ndarray) -> np.ndarray:
    """``tau`` as a float array of shape (3,).

    Raises
    ------
    ValueError
        If ``tau`` is not three finite numbers.
    """
    tau = np.asarray(tau, dtype=float)
    if tau.shape != (3,) or not np.all(np.isfinite(tau)):
        raise ValueError(f"tau must be 3 finite numbers, got {tau!r}")
    return tau


@dataclass(frozen=True)
class TauNormalization:
    """Generalized force ``tau`` <-> normalized pilot axes ``tau / tau_max`` (full stick = +-1).

    ArduSub-style commands (``MANUAL_CONTROL``, :mod:`links.mavlink.manual_control`)
    carry normalized axes; this is where they get their meaning in force.

    Parameters
    ----------
    tau_max : tuple of float
        (X [N], Y [N], N [N m]) of full stick on each axis.

    Raises
    ------
    ControllerConfigError
        If ``tau_max`` is not three positive finite numbers.
    """

    tau_max: tuple[float, float, float]

    def __post_init__(self) -> None:
        if len(self.tau_max) != 3 or not all(math.isfinite(v) and v > 0 for v in self.tau_max):
            raise ControllerConfigError(f"TauNormalization.tau_max must be three positive numbers, got {self.tau_max}")

    def normalize(self, tau: np.ndarray) -> np.ndarray:
        """Axes ``tau / tau_max`` (3,), not clipped: beyond +-1 the stick saturates.

        Raises
        ------
        ValueError
            If ``tau`` is not three finite numbers.
        """
        return checked_tau(tau) / np.asarray(self.tau_max)

    def denormalize(self, axes: np.ndarray) -> np.ndarray:
        """``tau`` (3,) of normalized ``axes``: ``axes * tau_max``."""
        return np.asarray(axes, dtype=float) * np.asarray(self.tau_max)


class ThrustAllocator:
    """Allocate ``tau = (X, Y, N)`` to four normalized thruster commands.

    Parameters
    ----------
    geometry : ThrusterGeometry, optional
        Thruster layout and thrust curve; :data:`DEFAULT_GEOMETRY` by default.

    Raises
    ------
    ControllerConfigError
        If the geometry's thrust map does not have full rank 3 (some force
        direction cannot be produced at all) or its limits are not positive.

    Notes
    -----
    All matrices are computed once here; :meth:`allocate` costs a few small numpy
    operations and is safe to call every control step (its measured cost is in
    ``docs/hil.md``). See the module docstring for the method.
    """

    def __init__(self, geometry: ThrusterGeometry = DEFAULT_GEOMETRY) -> None:
        if geometry.max_forward_N <= 0 or geometry.max_reverse_N <= 0:
            raise ControllerConfigError(
                "ThrusterGeometry: max_forward_N and max_reverse_N must be > 0, got "
                f"{geometry.max_forward_N} and {geometry.max_reverse_N}"
            )
        if geometry.exponent <= 0:
            raise ControllerConfigError(f"ThrusterGeometry.exponent must be > 0, got {geometry.exponent}")
        self.geometry = geometry
        self.thrust_matrix = geometry.matrix()
        if self.thrust_matrix.shape != (3, THRUSTER_COUNT):
            raise ControllerConfigError(f"ThrusterGeometry.matrix() must be 3x{THRUSTER_COUNT}, got {self.thrust_matrix.shape}")
        _, singular_values, right_vectors = np.linalg.svd(self.thrust_matrix)
        if singular_values[-1] <= 1e-9 * singular_values[0]:
            raise ControllerConfigError(
                "ThrusterGeometry: the thrust map has rank < 3 (singular values "
                f"{singular_values.tolist()}); some force direction cannot be produced"
            )
        self.pseudo_inverse = np.linalg.pinv(self.thrust_matrix)
        self.null_vector = right_vectors[-1]
        self.upper_thrust_N = np.full(THRUSTER_COUNT, float(geometry.max_forward_N))
        self.lower_thrust_N = np.full(THRUSTER_COUNT, -float(geometry.max_reverse_N))
        self._null_is_zero = np.abs(self.null_vector) <= 1e-12
        with np.errstate(divide="ignore"):
            inverse_null = np.where(self._null_is_zero, 0.0, 1.0 / self.null_vector)
        # z >= (first_bound - s * base_i) / n_i and z <= (second_bound - s * base_i) / n_i
        # after ordering by the sign of n_i:
        positive = self.null_vector > 0
        self._z_low_at_zero = np.where(positive, self.lower_thrust_N, self.upper_thrust_N) * inverse_null
        self._z_high_at_zero = np.where(positive, self.upper_thrust_N, self.lower_thrust_N) * inverse_null
        self._inverse_null = inverse_null

    # ------------------------------------------------------------------ thrusts
    def thrusts_for(self, tau: np.ndarray) -> tuple[np.ndarray, float]:
        """Feasible thrusts [N] for ``tau`` and the scale applied to it.

        Parameters
        ----------
        tau : array_like, shape (3,)
            Requested generalized force (X [N], Y [N], N [N m]).

        Returns
        -------
        thrusts : numpy.ndarray, shape (4,)
            Thrusts inside ``[-max_reverse_N, max_forward_N]`` with
            ``B @ thrusts == scale * tau``.
        scale : float
            1.0 if ``tau`` is feasible, else the largest feasible multiple in [0, 1).

        Raises
        ------
        ValueError
            If ``tau`` is not three finite numbers.
        """
        tau = checked_tau(tau)
        base = self.pseudo_inverse @ tau
        if np.all(base <= self.upper_thrust_N) and np.all(base >= self.lower_thrust_N):
            return base, 1.0
        z_interval = self._z_interval(base, 1.0)
        if z_interval is not None:
            z = float(np.clip(0.0, *z_interval))
            return self._clip(base + z * self.null_vector), 1.0
        scale = self._max_feasible_scale(base)
        low, high = self._z_bounds(base, scale)
        z = float(np.clip(0.0, low, high)) if low <= high else 0.5 * (low + high)
        return self._clip(scale * base + z * self.null_vector), scale

    def _clip(self, thrusts: np.ndarray) -> np.ndarray:
        return np.clip(thrusts, self.lower_thrust_N, self.upper_thrust_N)

    def _z_bounds(self, base: np.ndarray, scale: float) -> tuple[float, float]:
        """Bounds on the null-space coordinate from the rows with ``n_i != 0``."""
        shift = scale * base * self._inverse_null
        active = ~self._null_is_zero
        low = np.max((self._z_low_at_zero - shift)[active])
        high = np.min((self._z_high_at_zero - shift)[active])
        return float(low), float(high)

    def _z_interval(self, base: np.ndarray, scale: float) -> tuple[float, float] | None:
        scaled = scale * base
        fixed = self._null_is_zero
        if np.any(scaled[fixed] > self.upper_thrust_N[fixed]) or np.any(scaled[fixed] < self.lower_thrust_N[fixed]):
            return None
        low, high = self._z_bounds(base, scale)
        return (low, high) if low <= high else None

    def _max_feasible_scale(self, base: np.ndarray) -> float:
        """Largest ``s`` in [0, 1] for which some ``z`` makes ``s*base + z*n`` feasible."""
        candidates = [1.0]
        # Rows the null space cannot move: s * base_i inside its own limits.
        for i in np.flatnonzero(self._null_is_zero):
            if base[i] > 0:
                candidates.append(self.upper_thrust_N[i] / base[i])
            elif base[i] < 0:
                candidates.append(self.lower_thrust_N[i] / base[i])
        # Lower bound of row i: a_i - b_i s; upper bound of row j: c_j - b_j s,
        # with b = base / n. Need a_i - b_i s <= c_j - b_j s for all i, j:
        # (b_j - b_i) s <= c_j - a_i  (right side > 0 because the limits are).
        active = ~self._null_is_zero
        slope = (base * self._inverse_null)[active]
        low_at_zero = self._z_low_at_zero[active]
        high_at_zero = self._z_high_at_zero[active]
        gap = high_at_zero[None, :] - low_at_zero[:, None]  # [i, j] = c_j - a_i
        rate = slope[None, :] - slope[:, None]  # [i, j] = b_j - b_i
        binding = rate > _RELATIVE_TOLERANCE * max(1.0, float(np.max(np.abs(slope))))
        if np.any(binding):
            candidates.append(float(np.min(gap[binding] / rate[binding])))
        return max(0.0, min(candidates))

    # ---------------------------------------------------------------- commands
    def allocate(self, tau: np.ndarray) -> np.ndarray:
        """Normalized thruster commands in [-1, 1] for ``tau``.

        Parameters
        ----------
        tau : array_like, shape (3,)
            Requested generalized force (X [N], Y [N], N [N m]) in the body frame.

        Returns
        -------
        numpy.ndarray, shape (4,)
            Commands whose steady-state thrusts produce ``tau`` exactly when it
            is feasible, else the largest feasible multiple of ``tau`` (same
            direction, at least one thruster at its limit).

        Raises
        ------
        ValueError
            If ``tau`` is not three finite numbers.
        """
        thrusts, _ = self.thrusts_for(tau)
        return self.geometry.command_for_thrust(thrusts)

    def allocate_with_scale(self, tau: np.ndarray) -> tuple[np.ndarray, float]:
        """Like :meth:`allocate`, and also return the scale applied to ``tau`` (1.0 if feasible)."""
        thrusts, scale = self.thrusts_for(tau)
        return self.geometry.command_for_thrust(thrusts), scale

    def achieved_tau(self, commands: np.ndarray) -> np.ndarray:
        """Steady-state generalized force (3,) of normalized commands (saturated to [-1, 1])."""
        return self.thrust_matrix @ self.geometry.thrust(np.asarray(commands, dtype=float))

    def is_feasible(self, tau: np.ndarray) -> bool:
        """Whether ``tau`` can be produced exactly within the thruster limits."""
        return self.thrusts_for(tau)[1] >= 1.0
