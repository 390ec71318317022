"""How a node appears on the DroneCAN bus: node id, transfer priority, ESC indices.

The node classes (:class:`~links.dronecan.esc.RawCommandSender`,
:class:`~links.dronecan.esc.EscEndpoint`) take these as arguments and check them
with :func:`check_node`; configuration models check ESC index lists with
:func:`check_esc_indices`. Neither python-can nor dronecan is imported here, so
a configuration can be validated without them.
"""

from __future__ import annotations

from collections.abc import Sequence

from links.errors import LinkConfigError

DEFAULT_THRUSTER_COUNT = 4
"""Thrusters (ESCs) per vehicle: four horizontal thrusters, one ``RawCommand`` frame."""
DEFAULT_ESC_INDICES: tuple[int, ...] = tuple(range(DEFAULT_THRUSTER_COUNT))
"""ESC index of each thruster, in the vehicle's thruster order."""
RAW_COMMAND_MAX_ESCS = 20
"""Length limit of the ``RawCommand`` ``cmd`` array, so ESC indices are 0..19."""
DEFAULT_PRIORITY = 16
"""Transfer priority 0 (highest) .. 31 (lowest); ArduPilot sends ESC commands at high priority."""


def check_esc_indices(esc_indices: Sequence[int], thruster_count: int = DEFAULT_THRUSTER_COUNT) -> None:
    """Check that ``esc_indices`` are ``thruster_count`` distinct ESC indices in 0..19.

    Parameters
    ----------
    esc_indices : sequence of int
        ESC index (``RawCommand`` array index) of each thruster.
    thruster_count : int
        How many thrusters the vehicle has.

    Raises
    ------
    ValueError
        Saying which rule the list breaks (for pydantic validators).
    """
    indices = list(esc_indices)
    if len(indices) != thruster_count:
        raise ValueError(
            f"esc_indices has {len(indices)} entries but the thruster geometry has {thruster_count} thrusters"
        )
    if len(set(indices)) != len(indices):
        raise ValueError(f"esc_indices must be distinct, got {indices}")
    bad = [i for i in indices if not 0 <= i < RAW_COMMAND_MAX_ESCS]
    if bad:
        raise ValueError(f"esc_indices must be in 0..{RAW_COMMAND_MAX_ESCS - 1} (RawCommand length), got {bad}")


def check_node(
    owner: str, node_id: int, esc_indices: Sequence[int], priority: int, thruster_count: int
) -> tuple[int, tuple[int, ...], int]:
    """The node id, ESC indices and priority of a node, checked.

    Parameters
    ----------
    owner : str
        The node class, named in ESC index errors.
    node_id : int
        DroneCAN node id, 1..127.
    esc_indices : sequence of int
        See :func:`check_esc_indices`.
    priority : int
        Transfer priority, 0..31.
    thruster_count : int
        How many thrusters the vehicle has.

    Returns
    -------
    tuple
        ``(node_id, esc_indices, priority)`` as ``int``, tuple of ``int``, ``int``.

    Raises
    ------
    LinkConfigError
        Naming the field that is out of range.
    """
    if not 1 <= int(node_id) <= 127:
        raise LinkConfigError(f"DroneCAN node_id must be in 1..127, got {node_id}")
    if not 0 <= int(priority) <= 31:
        raise LinkConfigError(f"DroneCAN priority must be in 0..31, got {priority}")
    try:
        check_esc_indices(esc_indices, thruster_count)
    except ValueError as error:
        raise LinkConfigError(f"{owner}: {error}") from error
    return int(node_id), tuple(int(i) for i in esc_indices), int(priority)
