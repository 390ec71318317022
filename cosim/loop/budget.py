"""A run's solver budget: solves the fast backend hands to its safety net, counted per vehicle, stop past the budget.

The fast backend (``newton_sens``: Newton on the KKT system, then a
continuation) finishes a solve in tens of microseconds; a solve it cannot
finish goes to its safety net (FATROP, then IPOPT), which takes a whole
control period or more. A vehicle whose controller needs the safety net
often is not real-time deployable: on the vehicle each such solve is a
missed control deadline (the HIL watchdog, ``runtime.max_consecutive_misses``,
stops a run on them). The budget is a share of the run's control steps; a
run whose vehicle hands more solves than that to the safety net stops at the
step it did, with status ``solver_budget`` and the place it stopped in its
record (``stopped_at_s``, ``stop_reason``, ``solver_budget``).

The count is one of work (solves), never of wall time, so a run stops at
the same step on any machine and under any load; a run that stays within
the budget runs to its end and is the same run as without one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

from cosim.errors import ConfigError

if TYPE_CHECKING:  # (annotations only: the CLI imports this module for its default, before any library)
    from cosim.loop.control_loop import ControlLoop, StepRecord

#: A run's status when its solver budget stopped it.
SOLVER_BUDGET = "solver_budget"
#: The default budget of a tuning's runs: solves handed to the safety net in 1 % of the control steps.
DEFAULT_SAFETY_NET_BUDGET = 0.01


def check_budget_share(share: float | None, option: str = "--safety-net-budget") -> None:
    """A share of the control steps in [0, 1] (0: no budget), or None (no budget).

    Raises
    ------
    cosim.errors.ConfigError
        ``share`` is not a number in [0, 1].
    """
    if share is None:
        return
    if isinstance(share, bool) or not isinstance(share, (int, float)) or not (math.isfinite(share) and 0 <= share <= 1):
        raise ConfigError(f"{option}: a share of the control steps in [0, 1] (e.g. 0.01; 0: no budget), got {share!r}")


@dataclass(frozen=True)
class SolverBudget:
    """``share`` of a run's control steps (0 < share <= 1): the safety-net solves each vehicle may make.

    The call sequence (:func:`cosim.loop.session.run_scenario`): :meth:`watch`
    once the loop is built, the run, then :meth:`over` (did it stop the run?) and
    :meth:`record` for its metrics.
    """

    share: float

    def limit(self, control_steps: int) -> int:
        """The most solves a vehicle may hand to the safety net in a run of ``control_steps`` steps (at least 1)."""
        return max(1, math.floor(self.share * control_steps))

    def over(self, loop: ControlLoop, control_steps: int) -> dict[str, int]:
        """The vehicles past the budget, with their safety-net solves (empty: within it)."""
        limit = self.limit(control_steps)
        return {name: n for name, n in loop.controller.safety_net_solves().items() if n > limit}

    def watch(self, loop: ControlLoop, control_steps: int) -> None:
        """Add the rule that stops ``loop`` after the step where a vehicle went past the budget to its watchdog."""

        def over_budget(record: StepRecord) -> str | None:
            over = self.over(loop, control_steps)
            if not over:
                return None
            who = ", ".join(f"{name} {n}" for name, n in sorted(over.items()))
            return (f"solver budget: solves handed to the safety net ({who}) exceed {self.limit(control_steps)} "
                    f"by t={record.t_ns / 1e9:.3f} s; the run stopped after that step")

        loop.watchdog.after.append(over_budget)

    def record(self, loop: ControlLoop, control_steps: int) -> dict:
        """The metrics' ``solver_budget``: the share, the limit and each vehicle's safety-net solves."""
        return {"share": self.share, "limit": self.limit(control_steps), "safety_net_solves": loop.controller.safety_net_solves()}
