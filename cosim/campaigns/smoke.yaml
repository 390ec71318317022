# A tiny campaign for tests and a first look: 6 runs of half a simulated second
# (about 1-2 s each including the FMU load). `cosim campaign smoke --out results/smoke`
name: smoke
description: Negotiation rounds L x water current, on the docking scenario, very short runs.
base: docking
set:
  duration_s: 0.5
  controller.N: 5
  controller.backend: ipopt   # no code generation for this small shape in every worker
figures: false          # per-run PNGs off (the report still draws the campaign figures)
sweep:
  mode: grid
  axes:
    controller.L: [1, 2]
    plant.vehicle.current_ne:
      values: [[0.0, 0.0], [0.05, 0.0], [0.1, 0.0]]
      labels: [still, "0.05 m/s north", "0.10 m/s north"]
