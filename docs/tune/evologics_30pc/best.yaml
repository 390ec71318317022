# cosim tune: the fastest trial within limits in every seed that also held on 3 unseen seeds (3, 4, 5): trial 44 of the tuning in docs/tune/evologics_30pc (`cosim tune docking_acoustic --out DIR --trials 60 --seeds 3 -j 2 --set 'network.loss={kind: bernoulli, p: 0.3}'`)
# worst-seed t_dock 30.550 s; wire rate 3410 bit/s per vehicle (busiest, any seed)
# this file is its seed-0 run (0bd9497452ef): t_dock 30.55 s, max bearing violation 0.265 deg (limit 1.0)
# its settings: --set 'network.encoding={"kind": "quantised", "knots": 11, "position": {"range": 20.475, "bits": 10}, "heading": {"range": 3.141592653589793, "bits": 13}}' --set 'network.mac={"kind": "tdma", "max_range_m": 20, "cycle_quantum_ms": null}' --set 'negotiation.protocol="delay_tolerant"' --set negotiation.rounds_per_step=1 --set negotiation.send_period_rounds=4 --set negotiation.send_threshold_m=0.05 --set negotiation.keepalive_rounds=10 --set 'negotiation.dual_step_scale="fixed"' --set negotiation.dual_step_gain=1.6538371383717794 --set 'negotiation.own_plan="transmitted"' --set controller.kappa=100.94076231349538 --set controller.gamma=0.874274339046833 --set controller.cone_margin_deg_per_s=4.709512682809151 --set 'network.queue_policy="replace"'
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
  cone_margin_deg_per_s: 4.709512682809151
  cone_margin_max_deg: 10.0
  dt: 0.05
  dual_warm_start: keep
  gamma: 0.874274339046833
  kappa: 100.94076231349538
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
negotiation: {dual_step_gain: 1.6538371383717794, dual_step_scale: fixed, keepalive_rounds: 10, max_dual_step_scale: 4.0,
  own_plan: transmitted, protocol: delay_tolerant, rounds_per_step: 1, send_period_rounds: 4, send_threshold_m: 0.05}
network:
  charge_solver_time: false
  edges: {}
  encoding:
    heading: {bits: 13, range: 3.141592653589793}
    kind: quantised
    knots: 11
    position: {bits: 10, range: 20.475}
  key: dock-cosim-scenario-key
  loss: {kind: bernoulli, p: 0.3}
  mac: {cycle_quantum_ms: null, kind: tdma, max_range_m: 20}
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
