"""Constraint tightening of the camera cones by the age of the neighbour's data (issue 22, section 4).

The LOS duals (27) of an agent price the cone of half-angle ``alpha - delta``
with ``delta`` growing with the age of the neighbour's plan
(``MpcSettings.cone_margin_*``); zero margins are the cones as declared.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from controllers.agent import DmpcAgent, NegotiationMessage
from controllers.duals import update_los_dual
from controllers.los import bearing, cone_normal_components
from controllers.problem import Camera, DockingProblem, MpcSettings, Vehicle
from cosim.config.scenario import load_scenario
from cosim.tune.space import load_space

DEG = math.pi / 180
N = 10
#: The target sits 22 deg off the camera axis: inside the 25 deg cone, outside a cone tightened by more than 3 deg.
TARGET_BEARING_DEG = 22.0
TARGET_RANGE_M = 2.0


def tiny_problem(**mpc) -> DockingProblem:
    """v1 at rest at the origin, heading north, its port camera (-90 deg) on v2 at rest 22 deg off its axis."""
    direction = (-90.0 - TARGET_BEARING_DEG) * DEG
    v2 = (TARGET_RANGE_M * math.cos(direction), TARGET_RANGE_M * math.sin(direction), 0.0, 0.0, 0.0, 0.0)
    return DockingProblem(
        vehicles=(Vehicle("v1", (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)), Vehicle("v2", v2)),
        edges=(("v1", "v2"),),
        cameras=(Camera("v1.B", "v1", -90 * DEG, 25 * DEG, "v2"),),
        mpc=MpcSettings(N=N, **mpc),
    )


def plan_after_one_dual_step(problem: DockingProblem, data_age_steps: int) -> tuple[np.ndarray, np.ndarray]:
    """v1's LOS dual and its next plan, after one dual step with v2's (resting) plan made ``data_age_steps`` ago."""
    agent = DmpcAgent(problem, "v1", "ipopt")
    step = 40
    agent.begin_step(step, problem.initial_state("v1"))
    agent.solve_round(0)
    v2 = problem.initial_state("v2")
    plan = np.tile(v2[:3], (N, 1))
    agent.receive(NegotiationMessage("v2", step - data_age_steps, 0, plan, plan.copy()))
    agent.update_duals()
    agent.solve_round(1)
    return agent.lam["v1.B"].copy(), agent.predicted_states


def worst_bearing_deg(problem: DockingProblem, states: np.ndarray) -> float:
    """The largest |bearing| of the resting v2 off v1's camera axis along v1's plan [deg]."""
    target = np.asarray(problem.initial_state("v2")[:2])
    return float(np.max(np.abs(np.rad2deg(bearing(states[:, :3], target, -90 * DEG)))))


def test_tightened_normals_are_those_of_the_narrower_cone():
    headings = np.array([0.0, 0.4, -1.3])
    tightened = cone_normal_components(headings, -90 * DEG, 25 * DEG, margin=4 * DEG)
    narrower = cone_normal_components(headings, -90 * DEG, 21 * DEG)
    np.testing.assert_allclose(np.array(tightened), np.array(narrower), atol=1e-15)


def test_a_margin_prices_a_target_inside_the_declared_cone_but_outside_the_tightened_one():
    observer, target = np.zeros((1, 2)), np.array([[-0.75, -1.85]])  # 22 deg off the -90 deg axis, 2 m away
    lam = np.zeros((1, 2))
    untightened = update_los_dual(lam, 30.0, np.zeros(1), observer, target, -90 * DEG, 25 * DEG)
    tightened = update_los_dual(lam, 30.0, np.zeros(1), observer, target, -90 * DEG, 25 * DEG, margin=5 * DEG)
    assert np.all(untightened == 0.0)
    assert tightened.max() > 0.0


def test_margin_grows_with_data_age_and_is_capped():
    mpc = MpcSettings(dt=0.05, cone_margin_deg=0.5, cone_margin_deg_per_s=2.0, cone_margin_max_deg=3.0)
    margins = [math.degrees(mpc.cone_margin_rad(age)) for age in (0, 10, 20, 40, 400)]
    assert margins == pytest.approx([0.5, 1.5, 2.5, 3.0, 3.0])
    assert mpc.tightens_cones and not MpcSettings().tightens_cones


def test_older_neighbour_data_tightens_the_plan_towards_the_camera_axis():
    # (a 2 s horizon and light input weights: the plan can move within it)
    problem = tiny_problem(dt=0.2, R=(0.1, 0.1, 0.1), cone_margin_deg_per_s=8.0, cone_margin_max_deg=10.0)
    lam_fresh, plan_fresh = plan_after_one_dual_step(problem, data_age_steps=0)
    lam_aged, plan_aged = plan_after_one_dual_step(problem, data_age_steps=5)  # 1 s: an 8 deg margin
    lam_older, plan_older = plan_after_one_dual_step(problem, data_age_steps=10)  # 2 s: capped at 10 deg
    assert np.all(lam_fresh == 0.0)  # fresh data: no margin, the target is inside the cone
    assert 0.0 < lam_aged.max() < lam_older.max()  # the older the data, the harder the cone is priced
    fresh, aged, older = (worst_bearing_deg(problem, p) for p in (plan_fresh, plan_aged, plan_older))
    assert fresh == pytest.approx(TARGET_BEARING_DEG)  # nothing priced: the plan stays put
    assert older < aged - 0.01 < fresh - 0.05  # and the plan moves the target further inside (by 0.06, 0.09 deg)


def test_zero_margins_plan_as_the_declared_cone():
    declared = plan_after_one_dual_step(tiny_problem(), data_age_steps=20)
    zero_rate = plan_after_one_dual_step(tiny_problem(cone_margin_deg=0.0, cone_margin_deg_per_s=0.0), 20)
    np.testing.assert_array_equal(declared[1], zero_rate[1])
    assert np.all(declared[0] == 0.0)


def test_a_margin_that_closes_a_cone_is_refused():
    cfg = load_scenario("docking")
    data = cfg.model_dump()
    data["controller"].update(cone_margin_deg_per_s=1.0, cone_margin_max_deg=30.0)
    with pytest.raises(ValueError, match="cone_margin_max_deg"):
        type(cfg).model_validate(data)


def test_the_default_tuning_space_searches_the_margin_rate():
    space = load_space(None, {})
    assert "controller.cone_margin_deg_per_s" in [param.path for param in space.params]
