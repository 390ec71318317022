"""The controllers' declarative docking problem, built from a validated scenario config."""

from __future__ import annotations

import math

from controllers.model import VehicleParameters
from controllers.problem import (
    Camera,
    DockingProblem,
    FixedObject,
    MpcSettings,
    Vehicle,
)
from cosim.config.scenario import ScenarioConfig


def vehicle_parameters(cfg: ScenarioConfig) -> VehicleParameters:
    """The one vehicle model both the plant FMU and the controllers use."""
    v = cfg.plant.vehicle
    return VehicleParameters(M=v.M, D=v.D, D_quad=v.D_quad, tau_max=cfg.controller.tau_max)


def build_problem(cfg: ScenarioConfig) -> DockingProblem:
    """The declarative docking problem of a validated scenario."""
    c = cfg.controller
    params = vehicle_parameters(cfg)
    vehicles = tuple(Vehicle(v.name, tuple(v.x0), params) for v in cfg.vehicles)
    cameras = tuple(
        Camera(f"{v.name}.{cam.name}", v.name, math.radians(cam.phi_deg), math.radians(cam.alpha_deg), cam.target)
        for v in cfg.vehicles
        for cam in v.cameras
    )
    objects = tuple(FixedObject(o.name, tuple(o.position), dict(o.keep_within)) for o in cfg.objects)
    mpc = MpcSettings(dt=c.dt, N=c.N, L=c.L, kappa=c.kappa, gamma=c.gamma, P=c.P, W=c.W, R=c.R, dual_warm_start=c.dual_warm_start,
                      cone_margin_deg=c.cone_margin_deg, cone_margin_deg_per_s=c.cone_margin_deg_per_s,
                      cone_margin_max_deg=c.cone_margin_max_deg)
    return DockingProblem(vehicles=vehicles, edges=tuple(tuple(e) for e in cfg.graph.edges), cameras=cameras, objects=objects, mpc=mpc)
