# In-process software-in-the-loop: the controller paced to the wall clock,
# RawCommand frames on a python-can `virtual` bus, the ESC endpoints and the
# Thrusters4 + Vehicle3DOF FMUs in this process. A frame's arrival is its wall
# time since the run start, so the controller's computation time acts on the plant.
#   cosim hil hil_configs/sil_virtual.yaml --duration 10
scenario: docking
overrides:
  # The paper's distributed MPC (N = 30, L = 15 rounds, 30 solves a step) on the
  # code-generated Newton-KKT backend, which fits the 50 ms period here; IPOPT does
  # not (step times: docs/performance.md). Without that backend, use
  # [controller.mode=centralized, controller.N=10] (IPOPT; see docs/hil.md).
  - controller.backend=fast
duration_s: 30
actuation:
  mode: dronecan
  bus: {interface: virtual, bitrate: 1000000}
  controller_node_id: 10
  esc_node_id: 20
  esc_indices: [0, 1, 2, 3]
  esc_status: true
  thruster_step_s: 0.001
telemetry:
  connection: udpout:127.0.0.1:14550
  rate_hz: 10
runtime:
  realtime_priority: 10      # SCHED_FIFO if permitted (see bus_udp_multicast.yaml), else a warning
  max_consecutive_misses: 5
  can_log: asc
