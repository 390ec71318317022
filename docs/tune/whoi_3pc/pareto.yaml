# cosim tune: the trials within limits in every seed that no other beats in both t_dock and wire rate;
# each runs as `cosim run SCENARIO --set ...` with the tuning's own --set (the modem) first
pareto:
- trial: 53
  t_dock_s: 39.8
  wire_bits_per_s: 1240.0
  set:
  - 'network.encoding={"kind": "quantised", "knots": 4, "position": {"range": 20.475, "bits": 13}, "heading": {"range": 3.141592653589793, "bits": 11}}'
  - 'network.mac={"kind": "tdma", "max_range_m": 20, "cycle_quantum_ms": 100}'
  - negotiation.protocol="delay_tolerant"
  - negotiation.rounds_per_step=3
  - negotiation.send_period_rounds=4
  - negotiation.send_threshold_m=0.002
  - negotiation.keepalive_rounds=16
  - negotiation.dual_step_scale="elapsed"
  - negotiation.dual_step_gain=1.0781925248647017
  - negotiation.max_dual_step_scale=7.321085654719388
  - negotiation.own_plan="current"
  - controller.kappa=49.33318297360475
  - controller.gamma=1.0194262997315673
  - controller.cone_margin_deg_per_s=1.1761997214558486
  - network.queue_policy="replace"
- trial: 46
  t_dock_s: 25.95
  wire_bits_per_s: 1296.0
  set:
  - 'network.encoding={"kind": "quantised", "knots": 3, "position": {"range": 20.475, "bits": 11}, "heading": {"range": 3.141592653589793, "bits": 11}}'
  - 'network.mac={"kind": "tdma", "max_range_m": 20, "cycle_quantum_ms": 100}'
  - negotiation.protocol="delay_tolerant"
  - negotiation.rounds_per_step=3
  - negotiation.send_period_rounds=4
  - negotiation.send_threshold_m=0.002
  - negotiation.keepalive_rounds=17
  - negotiation.dual_step_scale="fixed"
  - negotiation.dual_step_gain=1.3118170113221719
  - negotiation.own_plan="current"
  - controller.kappa=73.018169059417
  - controller.gamma=0.8275599003461231
  - controller.cone_margin_deg_per_s=1.536575653478495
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
