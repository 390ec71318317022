# cosim tune: the trials within limits in every seed that no other beats in both t_dock and wire rate;
# each runs as `cosim run SCENARIO --set ...` with the tuning's own --set (the modem) first
pareto:
- trial: 44
  t_dock_s: 27.1
  wire_bits_per_s: 1280.0
  set:
  - 'network.encoding={"kind": "quantised", "knots": 5, "position": {"range": 20.475, "bits": 12}, "heading": {"range": 3.141592653589793, "bits": 8}}'
  - 'network.mac={"kind": "tdma", "max_range_m": 20, "cycle_quantum_ms": 100}'
  - negotiation.protocol="delay_tolerant"
  - negotiation.rounds_per_step=1
  - negotiation.send_period_rounds=4
  - negotiation.send_threshold_m=0.05
  - negotiation.keepalive_rounds=5
  - negotiation.dual_step_scale="fixed"
  - negotiation.dual_step_gain=1.8819939380943453
  - negotiation.own_plan="current"
  - controller.kappa=92.55398692467642
  - controller.gamma=0.9031157292047083
  - controller.cone_margin_deg_per_s=1.6126100926436742
  - network.queue_policy="replace"
- trial: 39
  t_dock_s: 25.95
  wire_bits_per_s: 1299.2
  set:
  - 'network.encoding={"kind": "quantised", "knots": 5, "position": {"range": 20.475, "bits": 12}, "heading": {"range": 3.141592653589793, "bits": 9}}'
  - 'network.mac={"kind": "tdma", "max_range_m": 20, "cycle_quantum_ms": 100}'
  - negotiation.protocol="delay_tolerant"
  - negotiation.rounds_per_step=1
  - negotiation.send_period_rounds=4
  - negotiation.send_threshold_m=0.05
  - negotiation.keepalive_rounds=4
  - negotiation.dual_step_scale="fixed"
  - negotiation.dual_step_gain=1.7543554713483378
  - negotiation.own_plan="current"
  - controller.kappa=59.93329130935685
  - controller.gamma=0.7578679713743884
  - controller.cone_margin_deg_per_s=1.8888816039256104
  - network.queue_policy="replace"
- trial: 19
  t_dock_s: 25.9
  wire_bits_per_s: 1650.1
  set:
  - 'network.encoding={"kind": "quantised", "knots": 7, "position": {"range": 20.475, "bits": 13}, "heading": {"range": 3.141592653589793, "bits": 10}}'
  - 'network.mac={"kind": "tdma", "max_range_m": 20, "cycle_quantum_ms": null}'
  - negotiation.protocol="delay_tolerant"
  - negotiation.rounds_per_step=2
  - negotiation.send_period_rounds=3
  - negotiation.send_threshold_m=0.01
  - negotiation.keepalive_rounds=2
  - negotiation.dual_step_scale="fixed"
  - negotiation.dual_step_gain=2.4072932331659285
  - negotiation.own_plan="current"
  - controller.kappa=66.82721775038537
  - controller.gamma=0.5102164916251607
  - controller.cone_margin_deg_per_s=1.6228550074985755
  - network.queue_policy="replace"
