# cosim tune: the trials within limits in every seed that no other beats in both t_dock and wire rate;
# each runs as `cosim run SCENARIO --set ...` with the tuning's own --set (the modem) first
pareto:
- trial: 40
  t_dock_s: 26.9
  wire_bits_per_s: 3494.4
  set:
  - 'network.encoding={"kind": "quantised", "knots": 5, "position": {"range": 20.475, "bits": 11}, "heading": {"range": 3.141592653589793, "bits": 11}}'
  - 'network.mac={"kind": "tdma", "max_range_m": 20, "cycle_quantum_ms": null}'
  - negotiation.protocol="delay_tolerant"
  - negotiation.rounds_per_step=2
  - negotiation.send_period_rounds=3
  - negotiation.send_threshold_m=0.05
  - negotiation.keepalive_rounds=10
  - negotiation.dual_step_scale="fixed"
  - negotiation.dual_step_gain=0.8171361877245154
  - negotiation.own_plan="transmitted"
  - controller.kappa=80.04761553333809
  - controller.gamma=1.4325872499184158
  - controller.cone_margin_deg_per_s=4.599832441130169
  - network.queue_policy="replace"
- trial: 56
  t_dock_s: 26.0
  wire_bits_per_s: 3600.0
  set:
  - 'network.encoding={"kind": "quantised", "knots": 3, "position": {"range": 20.475, "bits": 13}, "heading": {"range": 3.141592653589793, "bits": 8}}'
  - 'network.mac={"kind": "tdma", "max_range_m": 20, "cycle_quantum_ms": 100}'
  - negotiation.protocol="delay_tolerant"
  - negotiation.rounds_per_step=3
  - negotiation.send_period_rounds=3
  - negotiation.send_threshold_m=0.002
  - negotiation.keepalive_rounds=6
  - negotiation.dual_step_scale="fixed"
  - negotiation.dual_step_gain=0.9287960357153446
  - negotiation.own_plan="transmitted"
  - controller.kappa=101.67154959480304
  - controller.gamma=1.3452167250077989
  - controller.cone_margin_deg_per_s=4.148495380511248
  - network.queue_policy="replace"
