"""A validated scenario resolved once into what the run's components take (issue 21: config resolved once).

:func:`resolve_run` builds, from one :class:`~cosim.config.scenario.ScenarioConfig`,
the docking problem (the controllers' declarative statement), the network
(links, MAC, frame sizes: :meth:`~cosim.config.scenario.ScenarioConfig.resolved_network`,
made once during validation), the controller's settings and the negotiation's
settings, which the config spreads over three
sections (``negotiation``, ``controller.L`` for the paper's rounds and
``network.charge_solver_time``). Components take the narrow part they use
(do-mpc's settings object per block), never the whole config; the config
stays in the spec only for the run's identity and records.
"""

from __future__ import annotations

from dataclasses import dataclass

from controllers.problem import DockingProblem
from cosim.clock import to_ns
from cosim.config.problem import build_problem
from cosim.config.scenario import NegotiationConfig, ResolvedNetwork, ScenarioConfig
from links.modem.mac import TdmaSchedule


@dataclass(frozen=True)
class ControllerSpec:
    """Which controller runs, on which solver backend, every ``period_ns``."""

    mode: str
    backend: str
    period_ns: int


@dataclass(frozen=True)
class NegotiationSpec:
    """How the agents negotiate.

    Attributes
    ----------
    settings : NegotiationConfig
        The protocol and its settings (``negotiation.*``).
    paper_rounds : int
        Algorithm 1's rounds per control step (``controller.L``; the paper's protocol).
    charge_solver_time : bool
        Whether solver wall time is put on the virtual clock (``network.charge_solver_time``).
    mac_cycle_ns : int or None
        The TDMA cycle of the network's MAC (every vehicle's slot once: the shortest
        interval between two messages of one vehicle), None for a MAC without one.
    """

    settings: NegotiationConfig
    paper_rounds: int
    charge_solver_time: bool
    mac_cycle_ns: int | None = None

    @property
    def scaled_dual_steps(self) -> bool:
        """The delay-tolerant protocol scales each dual step by the rounds since the data last stepped."""
        return self.settings.protocol != "paper"


@dataclass(frozen=True)
class RunSpec:
    """One run's resolved parts; see the module docstring."""

    cfg: ScenarioConfig
    problem: DockingProblem
    controller: ControllerSpec
    negotiation: NegotiationSpec
    network: ResolvedNetwork

    def neighbours(self) -> dict[str, tuple[str, ...]]:
        """Vehicle name -> the neighbours its negotiation messages are addressed to."""
        return {n: self.problem.neighbours(n) for n in self.problem.names}


def resolve_run(cfg: ScenarioConfig) -> RunSpec:
    """Resolve a validated scenario once into the parts its components take."""
    c = cfg.controller
    network = cfg.resolved_network()
    mac_cycle_ns = network.mac.cycle_ns if isinstance(network.mac, TdmaSchedule) else None
    return RunSpec(
        cfg=cfg,
        problem=build_problem(cfg),
        controller=ControllerSpec(mode=c.mode, backend=c.backend, period_ns=to_ns(c.dt)),
        negotiation=NegotiationSpec(settings=cfg.negotiation, paper_rounds=c.L,
                                    charge_solver_time=cfg.network.charge_solver_time,
                                    mac_cycle_ns=mac_cycle_ns),
        network=network,
    )
