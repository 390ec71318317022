# The `docking` scenario against a plant the controllers do not know exactly:
# the FossenVehicle FMU (fmus/fossenvehicle) with Coriolis-centripetal terms,
# added mass with off-diagonal terms (M22 = 11, M33 = 1.05, M23 = M32 = 0.6
# against the controllers' diag(10, 10, 1)), coupled and quadratic damping
# and a thruster dead band (0.1 N, 0.02 N.m), and its own variable names. The
# controllers keep the project's model (plant.vehicle): the difference of the
# metrics against `docking` is what the mismatch costs (README, docs/fmi.md).
name: docking_mismatch
description: docking against FossenVehicle (Coriolis, added mass, quadratic damping, dead band) with the nominal controller model.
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
  vehicle: {M: [10, 10, 1], D: [30, 30, 1]}   # the controllers' model, as in `docking`
  fmu: FossenVehicle                          # a shipped FMU by name, or a path to any .fmu
  mapping:
    outputs: {N: north, E: east, psi: yaw, u: surge_velocity, v: sway_velocity, r: yaw_rate}
    inputs: {tau_X: force_surge, tau_Y: force_sway, tau_N: moment_yaw}
    current: {current_N: current_north, current_E: current_east}
    start: {N: initial_north, E: initial_east, psi: initial_yaw, u: initial_surge_velocity,
            v: initial_sway_velocity, r: initial_yaw_rate}
  parameters: {substeps: 2}                   # the FMU's defaults otherwise (fmus/README.md)
