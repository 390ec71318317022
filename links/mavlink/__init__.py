"""MAVLink 2 over pymavlink: endpoints, ArduSub's MANUAL_CONTROL, telemetry out, tlogs."""
