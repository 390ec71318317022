# The default search space of `cosim tune` for the docking scenarios (docs/tune.md).
# Dotted paths as for --set; types float (low, high, log), int (low, high), choice (values);
# `when` searches a path only where another has one of the listed values. The modem
# (network.preset, the link fields, the topology) is the user's and never searched.
# Without a modem (network.preset null) the network.* paths are left out.
params:
  negotiation.protocol: {type: choice, values: [delay_tolerant, paper]}
  controller.L: {type: int, low: 2, high: 15, when: {negotiation.protocol: [paper]}}
  negotiation.rounds_per_step: {type: int, low: 1, high: 3, when: {negotiation.protocol: [delay_tolerant]}}
  negotiation.send_period_rounds: {type: int, low: 1, high: 4, when: {negotiation.protocol: [delay_tolerant]}}
  negotiation.send_threshold_m: {type: choice, values: [null, 0.002, 0.01, 0.05], when: {negotiation.protocol: [delay_tolerant]}}
  negotiation.keepalive_rounds: {type: int, low: 2, high: 20, when: {negotiation.protocol: [delay_tolerant], negotiation.send_threshold_m: [0.002, 0.01, 0.05]}}
  negotiation.dual_step_scale: {type: choice, values: [elapsed, fixed], when: {negotiation.protocol: [delay_tolerant]}}
  negotiation.dual_step_gain: {type: float, low: 0.3, high: 4.0, log: true, when: {negotiation.protocol: [delay_tolerant]}}
  negotiation.max_dual_step_scale: {type: float, low: 1.0, high: 10.0, when: {negotiation.protocol: [delay_tolerant], negotiation.dual_step_scale: [elapsed]}}
  negotiation.own_plan: {type: choice, values: [transmitted, current], when: {negotiation.protocol: [delay_tolerant]}}
  controller.kappa: {type: float, low: 5.0, high: 120.0, log: true}
  controller.gamma: {type: float, low: 0.3, high: 10.0, log: true}
  # Constraint tightening of the camera cones by the age of the neighbour's plan (deg per s of age, capped
  # at controller.cone_margin_max_deg): a modem's latency and loss set the age, so one rate fits many modems.
  controller.cone_margin_deg_per_s: {type: float, low: 0.0, high: 5.0}
  network.encoding.knots: {type: int, low: 3, high: 12}
  network.encoding.position.bits: {type: int, low: 8, high: 14}
  network.encoding.heading.bits: {type: int, low: 8, high: 14}
  network.mac.kind: {type: choice, values: [tdma, csma, aloha]}
  network.mac.cycle_quantum_ms: {type: choice, values: [null, 50, 100], when: {network.mac.kind: [tdma]}}
  network.mac.backoff_ms: {type: float, low: 2.0, high: 50.0, log: true, when: {network.mac.kind: [csma]}}
  network.mac.max_delay_ms: {type: float, low: 0.0, high: 200.0, when: {network.mac.kind: [aloha]}}
  network.queue_policy: {type: choice, values: [replace, drop_tail]}
