"""One closed-loop run: config -> plants, agents, transport -> recorded results.

Data flows one way. :func:`build_problem` turns the validated config into the
controllers' declarative :class:`~controllers.problem.DockingProblem`;
:class:`ClosedLoop` steps the FMU plant (through :mod:`cosim.sim.plant`) and the
agents on the integer-nanosecond clock; :func:`run_scenario` writes
``timeseries.parquet``, ``metrics.json`` and the figures. A failure mid-run
(an FMU error) stops the run, and what was recorded up to then is still
written, with the error in ``metrics.json``.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from controllers.agent import DmpcAgent
from controllers.centralized import CentralizedMpc
from controllers.model import INPUT_NAMES, STATE_NAMES, VehicleParameters
from controllers.problem import Camera, DockingProblem, FixedObject, MpcSettings, Vehicle
from cosim.clock import to_ns, to_s
from cosim.config.scenario import ScenarioConfig
from cosim.errors import PROJECT_ERRORS
from cosim.loop.transports import Transport, make_transport
from cosim.sim.plant import FmuPlant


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
    mpc = MpcSettings(dt=c.dt, N=c.N, L=c.L, kappa=c.kappa, gamma=c.gamma, P=c.P, W=c.W, R=c.R, dual_warm_start=c.dual_warm_start)
    return DockingProblem(vehicles=vehicles, edges=tuple(tuple(e) for e in cfg.graph.edges), cameras=cameras, objects=objects, mpc=mpc)


@dataclass
class RunRecord:
    """What a run produced: the time series (one row per control step) and counters."""

    columns: dict[str, list] = field(default_factory=dict)
    solve_times_s: list[float] = field(default_factory=list)
    step_times_s: list[float] = field(default_factory=list)
    error: str | None = None

    def append(self, row: dict[str, float]) -> None:
        for k, v in row.items():
            self.columns.setdefault(k, []).append(v)

    @property
    def rows(self) -> int:
        return len(self.columns.get("time_s", []))

    def arrays(self) -> dict[str, np.ndarray]:
        return {k: np.asarray(v) for k, v in self.columns.items()}


class ClosedLoop:
    """The plant FMUs and the controllers of one scenario, on one virtual clock.

    Parameters
    ----------
    cfg : ScenarioConfig
        The validated scenario.
    plant : FmuPlant
        The vehicle plants (a small FMU system per vehicle).
    transport : Transport, optional
        What carries negotiation messages; default the ideal in-process link.
    """

    def __init__(self, cfg: ScenarioConfig, plant: FmuPlant, transport: Transport | None = None) -> None:
        self.cfg = cfg
        self.problem = build_problem(cfg)
        self.plant = plant
        self.period_ns = to_ns(cfg.controller.dt)
        self.steps = int(round(cfg.duration_s / cfg.controller.dt))
        names = self.problem.names
        if cfg.controller.mode == "distributed":
            self.agents = {n: DmpcAgent(self.problem, n, cfg.controller.backend) for n in names}
            self.central = None
        else:
            self.agents = {}
            self.central = CentralizedMpc(self.problem, cfg.controller.backend)
        self.transport = transport or make_transport(cfg, self.problem)
        self.rounds_skipped = 0
        self._busy_until_ns = 0  # last send time with charged solver time
        self.record = RunRecord()
        #: Called after every control step with (t_ns, states), e.g. a TelemetryObserver.
        self.observers: list = []

    # -- one control step ------------------------------------------------------

    def _negotiate(self, step: int, t_ns: int, states: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """Algorithm 1 for every agent: L rounds spread evenly over the control period.

        Round r starts at ``t + r * dt / L``. A message is usable in the dual
        update that closes round r only if the transport delivered it by the
        start of round r + 1. With ``network.charge_solver_time`` each agent
        sends when its solve is done (start + measured solve time) and a round
        cannot start before every agent has sent; rounds that would start past
        the control period are skipped (and counted).
        """
        L = self.cfg.controller.L
        charge = self.cfg.network.charge_solver_time
        end_ns = t_ns + self.period_ns
        self.transport.update_positions(states)
        for name, agent in self.agents.items():
            agent.begin_step(step, states[name])
        # (with charged solver time a step cannot start before the last send of the one before:
        # an agent that overran the period is still busy)
        round_start = max(t_ns, self._busy_until_ns) if charge else t_ns
        for r in range(L):
            last_send_ns = round_start
            if charge:
                outgoing = []
                for agent in self.agents.values():
                    n_solves = len(agent.counters.solve_times_s)
                    message = agent.solve_round(r)
                    outgoing.append((round_start + to_ns(agent.counters.solve_times_s[n_solves]), message))
                outgoing.sort(key=lambda item: item[0])  # (stable: agents that finish together go in order)
                for send_ns, message in outgoing:
                    self.transport.send(send_ns, message)
                last_send_ns = self._busy_until_ns = outgoing[-1][0]
            else:  # every agent sends at the round's start, in agent order
                for agent in self.agents.values():
                    self.transport.send(round_start, agent.solve_round(r))
            next_start = max(t_ns + self.period_ns * (r + 1) // L, last_send_ns)
            for receiver, message in self.transport.deliveries_until(min(next_start, end_ns)):
                self.agents[receiver].receive(message)
            for agent in self.agents.values():
                agent.update_duals()
            if next_start >= end_ns and r < L - 1:
                self.rounds_skipped += L - 1 - r
                break
            round_start = next_start
        return {n: a.control() for n, a in self.agents.items()}

    def control(self, step: int, t_ns: int, states: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """The inputs of every vehicle for control step ``step`` at ``t_ns`` from the measured states."""
        if self.central is not None:
            self.transport.update_positions(states)
            return self.central.control(step, states)
        return self._negotiate(step, t_ns, states)

    def _row(self, t_ns: int, states: dict[str, np.ndarray], taus: dict[str, np.ndarray], step_wall: float) -> dict:
        row = {"time_s": to_s(t_ns)}
        for name in self.problem.names:
            for k, s in enumerate(STATE_NAMES):
                row[f"{name}.{s}"] = float(states[name][k])
            for k, s in enumerate(INPUT_NAMES):
                row[f"{name}.{s}"] = float(taus[name][k])
        for name, agent in self.agents.items():
            row.update({f"{name}.{k}": v for k, v in agent.dual_norms().items()})
            row[f"{name}.stale_rounds"] = agent.counters.stale_rounds
            row[f"{name}.fallbacks"] = agent.counters.fallbacks
        row["step_ms"] = step_wall * 1e3
        return row

    def ready(self) -> None:
        """Finish the controllers' one-off work (code compilation) before the first step; idempotent.

        ``run`` calls it, so that no solve time (which ``network.charge_solver_time``
        puts on the virtual clock) includes a compiler run.
        """
        for agent in self.agents.values():
            agent.ready()
        if self.central is not None:
            self.central.solver.ready()

    def run(self, progress=None) -> RunRecord:
        """Step to the end (or to the first FMU error, which is kept in ``record.error``)."""
        rec = self.record
        self.ready()
        solvers = [a.counters for a in self.agents.values()] or [self.central.counters]
        for step in range(self.steps):
            t_ns = step * self.period_ns
            try:
                states = self.plant.states()
                n_solves = [len(c.solve_times_s) for c in solvers]
                start = time.perf_counter()
                taus = self.control(step, t_ns, states)
                step_wall = time.perf_counter() - start
                for c, n0 in zip(solvers, n_solves):
                    rec.solve_times_s.extend(c.solve_times_s[n0:])
                rec.step_times_s.append(step_wall)
                rec.append(self._row(t_ns, states, taus, step_wall))
                for observer in self.observers:
                    observer(t_ns, states)
                self.plant.apply(taus)
                self.plant.advance_to(t_ns + self.period_ns)
            except PROJECT_ERRORS as exc:
                rec.error = f"t={to_s(t_ns):.3f} s: {exc}"
                break
            except KeyboardInterrupt:
                rec.error = f"t={to_s(t_ns):.3f} s: interrupted"
                break
            if progress is not None:
                progress(step + 1, self.steps)
        return rec

    def metrics(self, ts: dict, solve_times_s, step_times_s) -> dict:
        """The docking metrics of a run of this loop (:func:`cosim.results.metrics.compute_metrics`, the scenario's criteria)."""
        from cosim.results.metrics import compute_metrics

        m = self.cfg.metrics
        return compute_metrics(ts, self.problem, m.dock_radius_m, m.dock_speed_mps, m.dock_hold_s, solve_times_s, step_times_s)

    def counters(self) -> dict:
        """Solver counters summed over agents (or the centralized solver)."""
        solvers = [a.counters for a in self.agents.values()] or [self.central.counters]
        return {
            "solves": sum(c.solves for c in solvers),
            "solver_fallbacks": sum(c.fallbacks for c in solvers),
            "stale_rounds": sum(c.stale_rounds for c in solvers),
            "rounds_skipped": self.rounds_skipped,
        }
