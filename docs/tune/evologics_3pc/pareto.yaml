# cosim tune: the trials within limits in every seed that no other beats in both t_dock and wire rate;
# each runs as `cosim run SCENARIO --set ...` with the tuning's own --set (the modem) first
pareto:
- trial: 39
  t_dock_s: 24.9
  wire_bits_per_s: 3400.0
  set:
  - 'network.encoding={"kind": "quantised", "knots": 3, "position": {"range": 20.475, "bits": 9}, "heading": {"range": 3.141592653589793, "bits": 8}}'
  - 'network.mac={"kind": "tdma", "max_range_m": 20, "cycle_quantum_ms": 100}'
  - negotiation.protocol="delay_tolerant"
  - negotiation.rounds_per_step=3
  - negotiation.send_period_rounds=3
  - negotiation.send_threshold_m=0.05
  - negotiation.keepalive_rounds=4
  - negotiation.dual_step_scale="fixed"
  - negotiation.dual_step_gain=0.35686038619917476
  - negotiation.own_plan="transmitted"
  - controller.kappa=96.39590090738835
  - controller.gamma=2.408627150247844
  - controller.cone_margin_deg_per_s=4.635911757745856
  - network.queue_policy="replace"
- trial: 55
  t_dock_s: 24.6
  wire_bits_per_s: 3640.0
  set:
  - 'network.encoding={"kind": "quantised", "knots": 4, "position": {"range": 20.475, "bits": 9}, "heading": {"range": 3.141592653589793, "bits": 8}}'
  - 'network.mac={"kind": "tdma", "max_range_m": 20, "cycle_quantum_ms": 50}'
  - negotiation.protocol="delay_tolerant"
  - negotiation.rounds_per_step=3
  - negotiation.send_period_rounds=2
  - negotiation.send_threshold_m=0.05
  - negotiation.keepalive_rounds=6
  - negotiation.dual_step_scale="fixed"
  - negotiation.dual_step_gain=0.6519959694703873
  - negotiation.own_plan="transmitted"
  - controller.kappa=111.7916706449253
  - controller.gamma=2.036400107779022
  - controller.cone_margin_deg_per_s=4.072347271482771
  - network.queue_policy="replace"
