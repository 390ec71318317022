# Table I of Nielsen, Johansen & Blanke (ECC 2018), reproduced faithfully.
# With R = 10 against a 1.5 s horizon the MPC moves the vehicles slowly: a
# faithful run closes well under 1 m of the 5.8 m gap in 60 s (DESIGN section 2).
# Camera mounts are not in Table I; these are the ones the initial conditions
# are consistent with (DESIGN section 2).
name: paper_table1
description: Table I of the paper, faithfully (slow by design).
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
  backend: ipopt
  dt: 0.05
  N: 30
  L: 15
  kappa: 30
  gamma: 2
  P: [15, 15, 15]
  W: [10, 10, 10]
  R: [10, 10, 10]
  tau_max: [5, 5, 1.5]
plant:
  fmi_version: "2.0"
  step_s: 0.005
  vehicle: {M: [10, 10, 1], D: [30, 30, 1]}
