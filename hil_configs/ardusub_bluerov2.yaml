# Two real ArduSub vehicles (e.g. BlueROV2 with BlueOS) over MAVLink. Set on each
# autopilot first (docs/hil.md, "ArduSub"): SYSID_THISMAV 1 and 2, SYSID_MYGCS 255,
# FS_PILOT_INPUT 2 (disarm) with FS_PILOT_TIMEOUT 1.0, FS_GCS_ENABLE 2, and route
# each vehicle's MAVLink to this computer (BlueOS MAVLink endpoints: UDP client to
# 192.168.2.1:14551 and :14552). A vehicle on USB: /dev/ttyACM0,115200.
#   cosim hil hil_configs/ardusub_bluerov2.yaml
scenario: docking
overrides:
  - controller.backend=fast
duration_s: 60
actuation:
  mode: mavlink
  mavlink:
    autopilots:
      v1: udpin:0.0.0.0:14551
      v2: udpin:0.0.0.0:14552    # or a serial port: /dev/ttyACM0,115200
    gcs_heartbeat_hz: 1
    heartbeat_timeout_s: 10
    command_timeout_s: 5
    state_rate_hz: 50
telemetry:
  connection: udpout:127.0.0.1:14550   # QGroundControl on this machine

runtime:
  realtime_priority: 10
  max_consecutive_misses: 3
  state_timeout_s: 0.3
