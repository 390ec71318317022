# Bench test without hardware, one command: `cosim hil` spawns `cosim esc-emulator`
# as a separate child process on the python-can udp_multicast bus (ESCs + plant FMUs
# in real time; vehicle state back as MAVLink LOCAL_POSITION_NED + ATTITUDE on
# udp 127.0.0.1:14570) and stops it at the end.
#   cosim hil hil_configs/bus_udp_multicast.yaml --duration 10
scenario: docking
overrides:
  # The paper's distributed MPC (N = 30, L = 15 rounds, 30 solves a step) on the
  # code-generated Newton-KKT backend, which fits the 50 ms period here; IPOPT does
  # not (step times: docs/performance.md). Without that backend, use
  # [controller.mode=centralized, controller.N=10] (IPOPT; see docs/hil.md).
  - controller.backend=fast
duration_s: 10
actuation:
  mode: dronecan
  bus:
    interface: udp_multicast
    channel: 239.74.163.2
    bitrate: 1000000
    options: {port: 43113}
  controller_node_id: 10
  esc_node_id: 20
  esc_indices: [0, 1, 2, 3]
  esc_status: true          # the emulator answers each RawCommand with esc.Status per ESC
  thruster_step_s: 0.001
emulator:
  spawn: true
  state_port: 14570
  step_s: 0.005
  state_rate_hz: 100
runtime:
  # A HIL runtime asks for the CPU first: SCHED_FIFO priority 10 for the controller and
  # the emulator child (needs root / CAP_SYS_NICE; otherwise a warning in hil.log and the
  # default priority). Deadline misses with and without it: docs/hil.md.
  realtime_priority: 10
  max_consecutive_misses: 5
  state_timeout_s: 0.5
  can_log: asc
