# ArduSub over MAVLink without a vehicle, one command: `cosim hil` spawns
# `cosim autopilot-emulator` (an EMULATOR of two ArduSub autopilots and their plant,
# not ArduSub) and is their ground station: HEARTBEAT, SET_MODE MANUAL (19),
# MAV_CMD_COMPONENT_ARM_DISARM, MANUAL_CONTROL at the control rate, the state from
# the autopilots' own LOCAL_POSITION_NED + ATTITUDE; neutral and disarm on every stop.
#   cosim hil hil_configs/ardusub_emulated.yaml --duration 10
scenario: docking
overrides:
  - controller.backend=fast
duration_s: 10
actuation:
  mode: mavlink
  mavlink:
    autopilots:                  # vehicle -> the ground station's end of its connection
      v1: udpin:127.0.0.1:14551
      v2: udpin:127.0.0.1:14552
    gcs_heartbeat_hz: 1
    heartbeat_timeout_s: 10
    state_rate_hz: 50
emulator:
  spawn: true
  step_s: 0.005
runtime:
  realtime_priority: 10
  max_consecutive_misses: 5
  state_timeout_s: 0.5
