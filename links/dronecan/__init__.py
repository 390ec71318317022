"""DroneCAN over python-can: the bus, transfers, and the ESC command and status messages.

Modules
-------
:mod:`~links.dronecan.bus`
    The bus description and opening it (python-can imported only there and then).
:mod:`~links.dronecan.node`
    Node ids, priorities and ESC indices, checked.
:mod:`~links.dronecan.transfer`
    DroneCAN v0 frame headers, broadcast transfers and their reassembly.
:mod:`~links.dronecan.esc`
    ``esc.RawCommand`` (sender, ESC endpoint) and ``esc.Status`` (model, monitor).
:mod:`~links.dronecan.timing`
    Classic CAN frame length in bit times (for a bus on a virtual clock).

Only the ``dronecan`` library's DSDL types and transport framing are used
(``dronecan.transport.Transfer.to_frames`` / ``from_frames``), over a plain
``can.BusABC``. ``dronecan.make_node`` is deliberately not used: its python-can
driver passes receive timeouts in milliseconds where python-can takes seconds
and calls ``flush_tx_buffer()``, which ``udp_multicast`` does not implement.
"""
