# cosim tune: the trials within limits in every seed that no other beats in both t_dock and wire rate;
# each runs as `cosim run SCENARIO --set ...` with the tuning's own --set (the modem) first
pareto:
- trial: 17
  t_dock_s: 32.6
  wire_bits_per_s: 2865.6
  set:
  - 'network.encoding={"kind": "quantised", "knots": 5, "position": {"range": 20.475, "bits": 12}, "heading": {"range": 3.141592653589793, "bits": 11}}'
  - 'network.mac={"cycle_quantum_ms": null, "kind": "tdma", "max_range_m": 20}'
  - negotiation.protocol="delay_tolerant"
  - negotiation.rounds_per_step=3
  - negotiation.send_period_rounds=3
  - negotiation.send_threshold_m=0.05
  - negotiation.keepalive_rounds=20
  - negotiation.dual_step_scale="elapsed"
  - negotiation.dual_step_gain=0.6923059483755866
  - negotiation.max_dual_step_scale=1.0048053431676234
  - negotiation.own_plan="current"
  - controller.kappa=21.494808417408695
  - controller.gamma=0.4885652589380161
  - controller.cone_margin_deg_per_s=4.757583673721565
  - network.queue_policy="replace"
- trial: 21
  t_dock_s: 25.5
  wire_bits_per_s: 3600.0
  set:
  - 'network.encoding={"kind": "quantised", "knots": 3, "position": {"range": 20.475, "bits": 13}, "heading": {"range": 3.141592653589793, "bits": 8}}'
  - 'network.mac={"cycle_quantum_ms": 100, "kind": "tdma", "max_range_m": 20}'
  - negotiation.protocol="delay_tolerant"
  - negotiation.rounds_per_step=3
  - negotiation.send_period_rounds=3
  - negotiation.send_threshold_m=null
  - negotiation.dual_step_scale="elapsed"
  - negotiation.dual_step_gain=0.6586714845512331
  - negotiation.max_dual_step_scale=1.1076624953792504
  - negotiation.own_plan="current"
  - controller.kappa=40.62580034708557
  - controller.gamma=0.6350976872345353
  - controller.cone_margin_deg_per_s=4.6608092256746545
  - network.queue_policy="replace"
