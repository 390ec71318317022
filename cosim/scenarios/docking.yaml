# The default scenario: Table I geometry, cameras and weights, with one change:
# the input weight R is 0.1 instead of 10. The dual step sizes and the horizon
# stay as in Table I. With it the gap of 5.8 m closes and the vehicles dock in
# about 31 s, with both LOS cones held at their limits on the way (see README).
name: docking
description: Table I geometry with a cheaper input weight (R = 0.1) so the vehicles dock within 60 s.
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
