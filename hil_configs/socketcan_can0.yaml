# A real CAN bus at 1 Mbit/s through a USB-CAN adapter (SocketCAN), e.g.
#   sudo ip link set can0 up type can bitrate 1000000
#   cosim hil hil_configs/socketcan_can0.yaml
# SocketCAN takes the bit rate from `ip link`; `bitrate` here is for the records.
# The vehicle state is expected as MAVLink LOCAL_POSITION_NED + ATTITUDE on
# udp 127.0.0.1:14570 (the vehicle's navigation, or `cosim esc-emulator
# --interface socketcan --channel can0` on a second machine/bus node).
# A real ESC obeys RawCommand from any node: one vehicle per bus (use
# actuation.vehicles.<name>.channel for a second adapter).
scenario: docking
overrides:
  # The paper's distributed MPC (N = 30, L = 15 rounds, 30 solves a step) on the
  # code-generated Newton-KKT backend, which fits the 50 ms period here; IPOPT does
  # not (step times: docs/performance.md). Without that backend, use
  # [controller.mode=centralized, controller.N=10] (IPOPT; see docs/hil.md).
  - controller.backend=fast
duration_s: 60
actuation:
  mode: dronecan
  bus: {interface: socketcan, channel: can0, bitrate: 1000000}
  controller_node_id: 10
  esc_node_id: 20
  esc_indices: [0, 1, 2, 3]
  esc_status: true
emulator:
  spawn: false
  state_port: 14570
runtime:
  max_consecutive_misses: 3
  state_timeout_s: 0.3
  can_log: blf
