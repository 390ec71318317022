"""Run metrics on synthetic time series: docking time, bearing violations."""

from __future__ import annotations

import math

import numpy as np
import pytest

from controllers.problem import Camera, DockingProblem, MpcSettings, Vehicle
from cosim.results.metrics import Verdict, compute_metrics, docking_time


def two_vehicles(v2_north: np.ndarray) -> tuple[dict, DockingProblem]:
    """v1 at the origin facing North with a camera on its axis; v2 on the given North track, E = 0.5 m."""
    T = len(v2_north)
    zeros = np.zeros(T)
    ts = {"time_s": np.arange(T) * 0.05}
    for name, north, east in (("v1", zeros, zeros), ("v2", v2_north, zeros + 0.5)):
        ts.update({f"{name}.N": north, f"{name}.E": east, f"{name}.psi": zeros})
        ts.update({f"{name}.{k}": zeros for k in ("u", "v", "r", "tau_X", "tau_Y", "tau_N")})
    problem = DockingProblem(
        vehicles=(Vehicle("v1", (0,) * 6), Vehicle("v2", (0,) * 6)),
        edges=(("v1", "v2"),),
        cameras=(Camera("v1.A", "v1", 0.0, math.radians(25), "v2"),),
        mpc=MpcSettings(),
    )
    return ts, problem


def test_bearing_violation_is_scored_outside_the_dock_radius():
    # v2 0.5 m to starboard and 0.5 m ahead: 45 deg off the axis, 20 deg outside the cone.
    ts, problem = two_vehicles(np.full(10, 0.5))
    m = compute_metrics(ts, problem, Verdict(), [], [0.01])
    assert m["bearing_violation_deg_by_camera"]["v1.A"] == pytest.approx(20.0, abs=1e-9)
    assert m["bearing_violation_time_s"]["v1.A"] == pytest.approx(0.5)


def test_bearing_at_contact_is_not_scored():
    # The same 45 deg bearing, but only 0.2 m apart (inside the 0.25 m dock radius): contact.
    ts, problem = two_vehicles(np.full(10, 0.5))
    ts["v2.N"] = np.full(10, 0.1)
    ts["v2.E"] = np.full(10, 0.1)
    m = compute_metrics(ts, problem, Verdict(), [], [0.01])
    assert m["max_bearing_violation_deg"] == 0.0


def test_docking_time_needs_the_hold():
    t = np.arange(0, 5, 0.05)
    dist = np.where(t < 2.0, 1.0, 0.1)
    speed = np.zeros_like(t)
    assert docking_time(t, dist, speed, 0.25, 0.05, 1.0) == pytest.approx(2.0)
    assert docking_time(t, np.where((t > 2) & (t < 2.5), 0.1, 1.0), speed, 0.25, 0.05, 1.0) is None
