"""The scenario's controllers behind one call: every vehicle's tau for one control step.

``distributed``: a :class:`~controllers.agent.DmpcAgent` per vehicle, negotiating
through a transport (:mod:`cosim.loop.transports`) in L rounds spread over the
control period (Algorithm 1; DESIGN section 4). ``centralized``: one
:class:`~controllers.centralized.CentralizedMpc` (18).

Call sequence: :meth:`Controller.ready` once, then :meth:`Controller.control`
once per control step, with increasing steps.
"""

from __future__ import annotations

import numpy as np

from controllers.agent import AgentCounters, DmpcAgent
from controllers.centralized import CentralizedMpc
from controllers.problem import DockingProblem
from cosim.clock import to_ns
from cosim.config.scenario import ScenarioConfig
from cosim.loop.transports import Transport, make_transport


class Controller:
    """Every vehicle's controller of one scenario.

    Parameters
    ----------
    cfg : ScenarioConfig
        The validated scenario (controller and network sections).
    problem : DockingProblem
        Its declarative problem (:func:`cosim.loop.problem.build_problem`).
    transport : Transport, optional
        What carries negotiation messages; default the one the config asks for.
    """

    def __init__(self, cfg: ScenarioConfig, problem: DockingProblem, transport: Transport | None = None) -> None:
        self.problem = problem
        self.period_ns = to_ns(cfg.controller.dt)
        self.rounds = cfg.controller.L
        self.charge_solver_time = cfg.network.charge_solver_time
        if cfg.controller.mode == "distributed":
            self.agents = {n: DmpcAgent(problem, n, cfg.controller.backend) for n in problem.names}
            self.central = None
        else:
            self.agents = {}
            self.central = CentralizedMpc(problem, cfg.controller.backend)
        self.transport = transport or make_transport(cfg, problem)
        self.rounds_skipped = 0
        self._busy_until_ns = 0  # last send time with charged solver time

    @property
    def solver_counters(self) -> list[AgentCounters]:
        """The counters of every solver (one per agent, or the centralized one)."""
        return [a.counters for a in self.agents.values()] or [self.central.counters]

    def ready(self) -> None:
        """Finish the one-off work (code compilation) before the first step; idempotent.

        So that no solve time (which ``network.charge_solver_time`` puts on the
        virtual clock, and a HIL deadline counts) includes a compiler run.
        """
        for agent in self.agents.values():
            agent.ready()
        if self.central is not None:
            self.central.solver.ready()

    def control(self, step: int, t_ns: int, states: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """The inputs of every vehicle for control step ``step`` at ``t_ns`` from the measured states."""
        self.transport.update_positions(states)
        if self.central is not None:
            return self.central.control(step, states)
        for name, agent in self.agents.items():
            agent.begin_step(step, states[name])
        self._negotiate(t_ns)
        return {n: a.control() for n, a in self.agents.items()}

    def _negotiate(self, t_ns: int) -> None:
        """Algorithm 1 for every agent: L rounds spread evenly over the control period.

        Round r starts at ``t + r * dt / L``. A message is usable in the dual
        update that closes round r only if the transport delivered it by the
        start of round r + 1. With ``network.charge_solver_time`` each agent
        sends when its solve is done (start + measured solve time) and a round
        cannot start before every agent has sent; rounds that would start past
        the control period are skipped (and counted).
        """
        L = self.rounds
        end_ns = t_ns + self.period_ns
        # (with charged solver time a step cannot start before the last send of the one before:
        # an agent that overran the period is still busy)
        round_start = max(t_ns, self._busy_until_ns) if self.charge_solver_time else t_ns
        for r in range(L):
            last_send_ns = self._send_round(r, round_start)
            next_start = max(t_ns + self.period_ns * (r + 1) // L, last_send_ns)
            for receiver, message in self.transport.deliveries_until(min(next_start, end_ns)):
                self.agents[receiver].receive(message)
            for agent in self.agents.values():
                agent.update_duals()
            if next_start >= end_ns and r < L - 1:
                self.rounds_skipped += L - 1 - r
                break
            round_start = next_start

    def _send_round(self, r: int, round_start: int) -> int:
        """Every agent solves round ``r`` and sends; returns the last send time."""
        if not self.charge_solver_time:  # every agent sends at the round's start, in agent order
            for agent in self.agents.values():
                self.transport.send(round_start, agent.solve_round(r))
            return round_start
        outgoing = []
        for agent in self.agents.values():
            n_solves = len(agent.counters.solve_times_s)
            message = agent.solve_round(r)
            outgoing.append((round_start + to_ns(agent.counters.solve_times_s[n_solves]), message))
        outgoing.sort(key=lambda item: item[0])  # (stable: agents that finish together go in order)
        for send_ns, message in outgoing:
            self.transport.send(send_ns, message)
        self._busy_until_ns = outgoing[-1][0]
        return self._busy_until_ns

    def row_fields(self) -> dict[str, float]:
        """Per agent, for the step's record: max |dual| per camera and edge, stale rounds and fallbacks so far."""
        row: dict[str, float] = {}
        for name, agent in self.agents.items():
            row.update({f"{name}.{k}": v for k, v in agent.dual_norms().items()})
            row[f"{name}.stale_rounds"] = agent.counters.stale_rounds
            row[f"{name}.fallbacks"] = agent.counters.fallbacks
        return row

    def counters(self) -> dict:
        """Solver counters summed over agents (or the centralized solver)."""
        solvers = self.solver_counters
        return {
            "solves": sum(c.solves for c in solvers),
            "solver_fallbacks": sum(c.fallbacks for c in solvers),
            "stale_rounds": sum(c.stale_rounds for c in solvers),
            "rounds_skipped": self.rounds_skipped,
        }
