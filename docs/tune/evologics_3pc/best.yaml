# cosim tune: the fastest trial within limits in every seed that also held on 3 unseen seeds (3, 4, 5): trial 55 of the tuning in docs/tune/evologics_3pc (`cosim tune docking_acoustic --out DIR --trials 60 --seeds 3 -j 2`)
# worst-seed t_dock 24.600 s; wire rate 3640 bit/s per vehicle (busiest, any seed)
# this file is its seed-0 run (ad397b5f7049): t_dock 24.5 s, max bearing violation 0.455 deg (limit 1.0)
# its settings: --set 'network.encoding={"kind": "quantised", "knots": 4, "position": {"range": 20.475, "bits": 9}, "heading": {"range": 3.141592653589793, "bits": 8}}' --set 'network.mac={"kind": "tdma", "max_range_m": 20, "cycle_quantum_ms": 50}' --set 'negotiation.protocol="delay_tolerant"' --set negotiation.rounds_per_step=3 --set negotiation.send_period_rounds=2 --set negotiation.send_threshold_m=0.05 --set negotiation.keepalive_rounds=6 --set 'negotiation.dual_step_scale="fixed"' --set negotiation.dual_step_gain=0.6519959694703873 --set 'negotiation.own_plan="transmitted"' --set controller.kappa=111.7916706449253 --set controller.gamma=2.036400107779022 --set controller.cone_margin_deg_per_s=4.072347271482771 --set 'network.queue_policy="replace"'
# `cosim run best.yaml` reproduces the seed-0 run's metrics.
actuation:
  bus:
    bitrate: 1000000
    channel: null
    interface: virtual
    options: {}
  controller_node_id: 10
  esc_indices: [0, 1, 2, 3]
  esc_node_id: 20
  esc_status: false
  mavlink:
    autopilot_component: 1
    autopilots: {}
    base_port: null
    command_timeout_s: 5.0
    gcs_heartbeat_hz: 1.0
    heartbeat_timeout_s: 10.0
    host: 127.0.0.1
    state_rate_hz: 50.0
    system_ids: {}
  mode: direct
  node_id_allocation: false
  priority: 16
  thruster_step_s: 0.001
  thruster_time_constant_s: null
  vehicles: {}
controller:
  L: 15
  N: 30
  P: [15.0, 15.0, 15.0]
  R: [0.1, 0.1, 0.1]
  W: [10.0, 10.0, 10.0]
  backend: fast
  cone_margin_deg: 0.0
  cone_margin_deg_per_s: 4.072347271482771
  cone_margin_max_deg: 10.0
  dt: 0.05
  dual_warm_start: keep
  gamma: 2.036400107779022
  kappa: 111.7916706449253
  mode: distributed
  tau_max: [5.0, 5.0, 1.5]
description: The docking scenario over the EvoLogics S2C R acoustic modem with 3 % loss, TDMA, compact messages and the delay-tolerant
  negotiation.
duration_s: 60.0
graph:
  edges:
  - [v1, v2]
limits: {distance_tolerance_m: 0.05, max_bearing_violation_deg: 1.0}
metrics: {dock_hold_s: 1.0, dock_radius_m: 0.25, dock_speed_mps: 0.05}
name: docking_acoustic
negotiation: {dual_step_gain: 0.6519959694703873, dual_step_scale: fixed, keepalive_rounds: 6, max_dual_step_scale: 4.0, own_plan: transmitted,
  protocol: delay_tolerant, rounds_per_step: 3, send_period_rounds: 2, send_threshold_m: 0.05}
network:
  charge_solver_time: false
  edges: {}
  encoding:
    heading: {bits: 8, range: 3.141592653589793}
    kind: quantised
    knots: 4
    position: {bits: 9, range: 20.475}
  key: dock-cosim-scenario-key
  loss: {kind: bernoulli, p: 0.03}
  mac: {cycle_quantum_ms: 50, kind: tdma, max_range_m: 20}
  preset: acoustic_evologics_s2c_r
  queue_policy: replace
  topology: shared_medium
objects:
- keep_within: {v1: 3.0}
  name: O_A
  position: [6.1, 3.0]
plant:
  fmi_version: '2.0'
  fmu: null
  isolation: auto
  mapping: null
  parameters: {}
  ssp: null
  step_s: 0.005
  vehicle:
    D: [30.0, 30.0, 1.0]
    D_quad: [0.0, 0.0, 0.0]
    M: [10.0, 10.0, 1.0]
    current_ne: [0.0, 0.0]
    substeps: 1
seed: 0
telemetry: null
vehicles:
- cameras:
  - {alpha_deg: 25.0, name: A, phi_deg: 0.0, target: O_A}
  - {alpha_deg: 25.0, name: B, phi_deg: -90.0, target: v2}
  name: v1
  plant: null
  x0: [4.0, 3.0, -0.2, 0.0, 0.0, 0.0]
- cameras:
  - {alpha_deg: 25.0, name: A, phi_deg: 90.0, target: v1}
  name: v2
  plant: null
  x0: [1.0, -2.0, -0.58, 0.0, 0.0, 0.0]
