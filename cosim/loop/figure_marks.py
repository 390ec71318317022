"""What a run's figures mark beyond its time series, taken from the scenario and the metrics."""

from __future__ import annotations

from cosim.config.scenario import ScenarioConfig
from cosim.results.figures import RunMarks


def run_marks(cfg: ScenarioConfig, metrics: dict) -> RunMarks:
    """t_dock (from ``metrics``), the control period, the run's length and each sender's modem capacity.

    A sender's capacity is the largest bitrate of the links it sends on; on a
    shared medium every sender's is the medium's.
    """
    capacity: dict[str, float] = {}
    net = cfg.network
    if net is not None and net.preset is not None:
        for (src, _dst), link in net.links([tuple(e) for e in cfg.graph.edges]).items():
            capacity[src] = max(capacity.get(src, 0.0), float(link.bitrate_bps))
    return RunMarks(t_dock_s=metrics.get("t_dock_s"), control_period_s=cfg.controller.dt,
                    capacity_bps=capacity, duration_s=cfg.duration_s)
