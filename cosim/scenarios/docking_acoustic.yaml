# Docking over a real acoustic modem: the `docking` geometry and tuning, negotiated over the
# EvoLogics S2C R preset (13.9 kbit/s, half-duplex, 50 ms latency) with 3 % Bernoulli fragment
# loss. The paper's protocol (15 exchanges of 720-byte plans every 50 ms) delivers nothing over
# this modem; what makes it dock (docs/links.md):
# - a TDMA MAC: one slot per vehicle, sized for one message + guard (20 m at 1500 m/s) +
#   turnaround and lengthened so that the cycle is 4 control periods (2 x 100 ms);
# - the `replace` driver queue: the slot always carries the newest plan;
# - compact messages: 6 of the 30 knots, fixed point relative to the sender's pose (1 cm,
#   0.088 deg), one signed 102-byte MAVLink 2 frame;
# - the delay-tolerant negotiation: a solve every control step from the prices held, a dual
#   step only with fresh neighbour data, kappa and gamma scaled with the control periods since
#   the last one (x 1.6, at most 4 periods: 6.4 kappa per 200 ms exchange).
#   cosim run docking_acoustic
name: docking_acoustic
description: The docking scenario over the EvoLogics S2C R acoustic modem with 3 % loss, TDMA, compact messages and the delay-tolerant negotiation.
duration_s: 60
seed: 0
vehicles:
  - name: v1
    x0: [4.0, 3.0, -0.2, 0.0, 0.0, 0.0]
    cameras:
      - {name: A, phi_deg: 0, alpha_deg: 25, target: O_A}    # inspects the object
      - {name: B, phi_deg: -90, alpha_deg: 25, target: v2}   # port camera on vehicle 2
  - name: v2
    x0: [1.0, -2.0, -0.58, 0.0, 0.0, 0.0]
    cameras:
      - {name: A, phi_deg: 90, alpha_deg: 25, target: v1}    # starboard camera on vehicle 1
objects:
  - {name: O_A, position: [6.1, 3.0], keep_within: {v1: 3.0}}
graph:
  edges: [[v1, v2]]
controller:
  mode: distributed
  backend: fast        # newton_sens for the agents (same closed loop as ipopt to < 0.1 mm, see README); ipopt for centralized
  dt: 0.05
  N: 30
  L: 15
  kappa: 30
  gamma: 2
  P: [15, 15, 15]
  W: [10, 10, 10]
  R: [0.1, 0.1, 0.1]   # tuned: Table I has 10, which barely moves the vehicles
  tau_max: [5, 5, 1.5]
plant:
  fmi_version: "2.0"
  step_s: 0.005
  vehicle: {M: [10, 10, 1], D: [30, 30, 1]}
network:
  preset: acoustic_evologics_s2c_r
  loss: {kind: bernoulli, p: 0.03}
  topology: shared_medium      # one broadcast reaches every neighbour
  mac: {kind: tdma, max_range_m: 20, cycle_quantum_ms: 50}
  queue_policy: replace
  encoding: "quantised:6"
negotiation:
  protocol: delay_tolerant
  rounds_per_step: 1
  send_period_rounds: 1
  dual_step_scale: elapsed
  dual_step_gain: 1.6
  max_dual_step_scale: 4
