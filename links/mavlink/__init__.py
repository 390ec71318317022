"""MAVLink 2 over pymavlink: endpoints, ArduSub's MANUAL_CONTROL, telemetry out, tlogs.

Modules
-------
:mod:`~links.mavlink.connection`
    Connection strings checked without opening anything; free local ports.
:mod:`~links.mavlink.endpoint`
    :class:`~links.mavlink.endpoint.MavlinkEndpoint`: one connection, explicit dialect.
:mod:`~links.mavlink.manual_control`
    Normalized pilot axes <-> ``MANUAL_CONTROL`` fields.
:mod:`~links.mavlink.telemetry`
    When a vehicle's telemetry is due, and sending it.
:mod:`~links.mavlink.tlog`
    pymavlink's ``.tlog`` traffic-log format.
"""
