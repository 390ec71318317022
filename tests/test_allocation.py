"""Thrust allocation: exact round trip when feasible, direction-preserving scaling when not."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import linprog

from controllers.allocation import ThrustAllocator
from controllers.errors import ControllerConfigError
from controllers.thrusters import DEFAULT_GEOMETRY, ThrusterGeometry

TAU_BOX = np.array([5.0, 5.0, 1.5])
ASYMMETRIC_CUBIC = ThrusterGeometry(max_forward_N=8.0, max_reverse_N=4.0, exponent=1.7)


def lp_max_scale(geometry: ThrusterGeometry, tau: np.ndarray) -> float:
    """Reference: max s s.t. B f = s tau, -F_rev <= f <= F_fwd, 0 <= s <= 1 (scipy HiGHS)."""
    b = geometry.matrix()
    # variables [f0..f3, s]; maximize s
    cost = np.zeros(5)
    cost[-1] = -1.0
    a_eq = np.hstack([b, -tau[:, None]])
    bounds = [(-geometry.max_reverse_N, geometry.max_forward_N)] * 4 + [(0.0, 1.0)]
    result = linprog(cost, A_eq=a_eq, b_eq=np.zeros(3), bounds=bounds, method="highs")
    assert result.status == 0
    return float(result.x[-1])


def steady_tau(geometry: ThrusterGeometry, commands: np.ndarray) -> np.ndarray:
    return geometry.matrix() @ geometry.thrust(commands)


@pytest.mark.parametrize("geometry", [DEFAULT_GEOMETRY, ASYMMETRIC_CUBIC], ids=["default", "asym_cubic"])
def test_round_trip_random_feasible_tau(geometry: ThrusterGeometry) -> None:
    allocator = ThrustAllocator(geometry)
    rng = np.random.default_rng(7)
    checked = 0
    for tau in rng.uniform(-TAU_BOX, TAU_BOX, size=(2000, 3)):
        commands, scale = allocator.allocate_with_scale(tau)
        assert np.all(np.abs(commands) <= 1.0)
        if geometry is DEFAULT_GEOMETRY:
            assert scale == 1.0
        if scale == 1.0:
            np.testing.assert_allclose(steady_tau(geometry, commands), tau, atol=1e-9, rtol=0)
            checked += 1
    assert checked > 1000


def test_whole_box_is_feasible_with_default_geometry() -> None:
    allocator = ThrustAllocator(DEFAULT_GEOMETRY)
    # The feasible set is convex, so the box is inside it iff its 8 corners are.
    for signs in np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).T.reshape(-1, 3):
        tau = signs * TAU_BOX
        commands, scale = allocator.allocate_with_scale(tau)
        assert scale == 1.0, tau
        np.testing.assert_allclose(allocator.achieved_tau(commands), tau, atol=1e-9, rtol=0)
        # and with the minimum-norm thrusts alone (no null-space correction needed)
        base = allocator.pseudo_inverse @ tau
        assert np.all(base <= DEFAULT_GEOMETRY.max_forward_N)
        assert np.all(base >= -DEFAULT_GEOMETRY.max_reverse_N)


def test_minimum_norm_solution_is_used_when_it_is_feasible() -> None:
    allocator = ThrustAllocator(DEFAULT_GEOMETRY)
    tau = np.array([2.0, -1.0, 0.3])
    thrusts, scale = allocator.thrusts_for(tau)
    assert scale == 1.0
    np.testing.assert_allclose(thrusts, np.linalg.pinv(DEFAULT_GEOMETRY.matrix()) @ tau, atol=1e-12)
    assert abs(float(allocator.null_vector @ thrusts)) < 1e-12


@pytest.mark.parametrize("geometry", [DEFAULT_GEOMETRY, ASYMMETRIC_CUBIC], ids=["default", "asym_cubic"])
def test_infeasible_tau_keeps_direction_and_saturates_a_thruster(geometry: ThrusterGeometry) -> None:
    allocator = ThrustAllocator(geometry)
    rng = np.random.default_rng(11)
    for tau in rng.uniform(-1, 1, size=(500, 3)) * TAU_BOX * 6.0:
        commands, scale = allocator.allocate_with_scale(tau)
        achieved = allocator.achieved_tau(commands)
        if scale < 1.0:
            # same direction: achieved == scale * tau
            np.testing.assert_allclose(achieved, scale * tau, atol=1e-9 * max(1.0, np.abs(tau).max()), rtol=0)
            assert float(achieved @ tau) > 0
            assert np.max(np.abs(commands)) == pytest.approx(1.0, abs=1e-9)
            # and the scale is optimal (the LP over all thrusts agrees)
            assert scale == pytest.approx(lp_max_scale(geometry, tau), abs=1e-7)
        else:
            np.testing.assert_allclose(achieved, tau, atol=1e-9, rtol=0)


def test_null_space_rescues_tau_that_saturates_minimum_norm_thrusts() -> None:
    allocator = ThrustAllocator(ASYMMETRIC_CUBIC)
    rng = np.random.default_rng(3)
    rescued = 0
    for tau in rng.uniform(-1, 1, size=(3000, 3)) * TAU_BOX * 3.0:
        base = allocator.pseudo_inverse @ tau
        saturates = np.any(base > ASYMMETRIC_CUBIC.max_forward_N) or np.any(base < -ASYMMETRIC_CUBIC.max_reverse_N)
        lp_scale = lp_max_scale(ASYMMETRIC_CUBIC, tau) if saturates else 1.0
        if saturates and lp_scale >= 1.0 - 1e-9:
            commands, scale = allocator.allocate_with_scale(tau)
            assert scale == 1.0
            np.testing.assert_allclose(allocator.achieved_tau(commands), tau, atol=1e-9)
            rescued += 1
        if rescued >= 20:
            break
    assert rescued >= 20


def test_zero_tau_gives_zero_commands() -> None:
    np.testing.assert_array_equal(ThrustAllocator().allocate(np.zeros(3)), np.zeros(4))


@pytest.mark.parametrize("bad", [[1.0, 2.0], [np.nan, 0.0, 0.0], [np.inf, 0.0, 0.0]])
def test_bad_tau_raises(bad: list[float]) -> None:
    with pytest.raises(ValueError, match="tau"):
        ThrustAllocator().allocate(np.array(bad))


def test_singular_geometry_is_rejected() -> None:
    parallel = ThrusterGeometry(angle_deg=(0.0, 0.0, 0.0, 0.0), y=(0.0, 0.0, 0.0, 0.0))
    with pytest.raises(ControllerConfigError, match="rank"):
        ThrustAllocator(parallel)


def test_command_for_thrust_inverts_thrust_curve() -> None:
    commands = np.linspace(-1.0, 1.0, 41)
    for geometry in (DEFAULT_GEOMETRY, ASYMMETRIC_CUBIC):
        np.testing.assert_allclose(geometry.command_for_thrust(geometry.thrust(commands)), commands, atol=1e-12)
    assert DEFAULT_GEOMETRY.command_for_thrust(np.array([100.0, -100.0])).tolist() == [1.0, -1.0]


@settings(max_examples=200, deadline=None)
@given(
    st.tuples(
        st.floats(-30, 30, allow_nan=False),
        st.floats(-30, 30, allow_nan=False),
        st.floats(-10, 10, allow_nan=False),
    )
)
def test_property_commands_bounded_and_tau_scaled(tau_tuple: tuple[float, float, float]) -> None:
    tau = np.array(tau_tuple)
    allocator = ThrustAllocator(ASYMMETRIC_CUBIC)
    commands, scale = allocator.allocate_with_scale(tau)
    assert np.all(np.abs(commands) <= 1.0)
    assert 0.0 <= scale <= 1.0
    np.testing.assert_allclose(allocator.achieved_tau(commands), scale * tau, atol=1e-8)
