"""Two HIL runs on one machine never share a bus, a state port or node IDs by accident.

A run's shared resources (:func:`shared_resources`: a ``udp_multicast``
group and port, a real CAN interface, the UDP port the vehicle state comes
back on) are claimed machine-wide before anything is opened
(:class:`ResourceClaim`: one :class:`cosim.ownership.MachineClaim` per resource,
an abstract UNIX socket whose name derives from the resource, so every process
of the machine sees it whoever runs it and whatever ``$TMPDIR`` says; the
kernel frees it when the run's process dies). A run that would share one is
refused with a message naming it and the process holding it.

``cosim hil --instance K`` moves a run to its own resources
(:func:`at_instance`): the multicast port + K, the state port + K, and on a
real CAN interface (one physical bus) the node IDs + 16 K; ``--instance auto``
takes the first K whose resources are free, and the run logs which.
"""

from __future__ import annotations

from cosim.config.hil import HilSettings
from cosim.config.scenario import ScenarioConfig
from cosim.errors import ConfigError
from cosim.ownership import LockHeld, MachineClaim, holder_pid

#: python-can's default port of the ``udp_multicast`` interface.
UDP_MULTICAST_PORT = 43113
#: How far apart two instances' node IDs are on a real CAN interface.
NODE_ID_STRIDE = 16
#: ``--instance auto`` tries instances 0 .. AUTO_INSTANCES - 1.
AUTO_INSTANCES = 50


def shared_resources(hil: HilSettings, cfg: ScenarioConfig) -> list[str]:
    """The machine-wide resources a run takes (``virtual`` buses are private to a process: none)."""
    out = []
    act = cfg.actuation
    if act.mode == "dronecan" and act.bus.interface != "virtual":
        if act.bus.interface == "udp_multicast":
            port = act.bus.options.get("port", UDP_MULTICAST_PORT)
            out.append(f"udp_multicast {act.bus.channel}:{port}")
        else:
            channels = {act.bus.channel, *(v.channel for v in act.vehicles.values() if v.channel)}
            out += [f"CAN {act.bus.interface} {channel} node ids {act.controller_node_id}+" for channel in sorted(map(str, channels))]
        out.append(f"state port udp 127.0.0.1:{hil.emulator.state_port}")
    return out


def at_instance(hil: HilSettings, cfg: ScenarioConfig, instance: int) -> tuple[HilSettings, ScenarioConfig]:
    """The run moved to instance ``instance`` (0: as configured); see the module docstring."""
    if instance < 0:
        raise ConfigError(f"--instance: a number >= 0 or 'auto', got {instance}")
    if instance == 0:
        return hil, cfg
    act = cfg.actuation
    if act.bus.interface == "udp_multicast":
        options = {**act.bus.options, "port": act.bus.options.get("port", UDP_MULTICAST_PORT) + instance}
        act = act.model_copy(update={"bus": act.bus.model_copy(update={"options": options})})
    elif act.bus.interface != "virtual":
        shift = NODE_ID_STRIDE * instance
        if max(act.controller_node_id, act.esc_node_id) + shift + len(cfg.vehicles) > 127:
            raise ConfigError(f"--instance {instance}: node ids + {shift} would pass 127 on {act.bus.interface}")
        act = act.model_copy(update={"controller_node_id": act.controller_node_id + shift,
                                     "esc_node_id": act.esc_node_id + shift})
    port = hil.emulator.state_port + instance
    if port > 65535:
        raise ConfigError(f"--instance {instance}: the state port {port} would pass 65535")
    hil = hil.model_copy(update={"emulator": hil.emulator.model_copy(update={"state_port": port})})
    return hil, cfg.model_copy(update={"actuation": act})


class ResourceClaim:
    """Machine-wide exclusive claims on named resources (a context manager; see the module docstring)."""

    def __init__(self, resources: list[str]) -> None:
        self.resources = resources
        self._claims: list[MachineClaim] = []

    def acquire(self) -> None:
        """Claim every resource, or none (a ConfigError names the one held elsewhere)."""
        if self._claims:
            return
        try:
            for resource in self.resources:
                claim = MachineClaim(f"hil {resource}")
                try:
                    claim.acquire()
                except LockHeld:
                    holder = holder_pid(claim.resource) or "?"
                    raise ConfigError(f"{resource} is in use by another run (pid {holder}); "
                                      "pass --instance K (or --instance auto) to run beside it") from None
                self._claims.append(claim)
        except BaseException:
            self.release()
            raise

    def release(self) -> None:
        for claim in self._claims:
            claim.release()
        self._claims = []

    def __enter__(self) -> ResourceClaim:
        self.acquire()
        return self

    def __exit__(self, *exc) -> None:
        self.release()


def claim_instance(hil: HilSettings, cfg: ScenarioConfig, instance: int | str) -> tuple[HilSettings, ScenarioConfig, ResourceClaim, int]:
    """The run at ``instance`` (a number, or ``"auto"``: the first free one) with its resources claimed.

    Returns the moved configs, the claim (held; a ``with`` block around the run releases it) and the instance.
    """
    candidates = range(AUTO_INSTANCES) if instance == "auto" else [int(instance)]
    for k in candidates:
        moved_hil, moved_cfg = at_instance(hil, cfg, k)
        claim = ResourceClaim(shared_resources(moved_hil, moved_cfg))
        try:
            claim.acquire()
        except ConfigError:
            if instance != "auto":
                raise
            continue
        return moved_hil, moved_cfg, claim, k
    raise ConfigError(f"--instance auto: instances 0..{AUTO_INSTANCES - 1} are all in use")
