# cosim tune: the trials within limits in every seed that no other beats in both t_dock and wire rate;
# each runs as `cosim run SCENARIO --set ...` with the tuning's own --set (the modem) first
pareto:
- trial: 42
  t_dock_s: 31.85
  wire_bits_per_s: 2626.4
  set:
  - 'network.encoding={"kind": "quantised", "knots": 9, "position": {"range": 20.475, "bits": 9}, "heading": {"range": 3.141592653589793, "bits": 13}}'
  - 'network.mac={"kind": "tdma", "max_range_m": 20, "cycle_quantum_ms": null}'
  - negotiation.protocol="delay_tolerant"
  - negotiation.rounds_per_step=1
  - negotiation.send_period_rounds=4
  - negotiation.send_threshold_m=0.05
  - negotiation.keepalive_rounds=14
  - negotiation.dual_step_scale="fixed"
  - negotiation.dual_step_gain=1.157964212501232
  - negotiation.own_plan="transmitted"
  - controller.kappa=110.4514572640716
  - controller.gamma=1.0642942818839056
  - controller.cone_margin_deg_per_s=3.715951422522144
  - network.queue_policy="replace"
- trial: 45
  t_dock_s: 28.25
  wire_bits_per_s: 3265.3
  set:
  - 'network.encoding={"kind": "quantised", "knots": 12, "position": {"range": 20.475, "bits": 9}, "heading": {"range": 3.141592653589793, "bits": 12}}'
  - 'network.mac={"kind": "tdma", "max_range_m": 20, "cycle_quantum_ms": null}'
  - negotiation.protocol="delay_tolerant"
  - negotiation.rounds_per_step=1
  - negotiation.send_period_rounds=4
  - negotiation.send_threshold_m=0.05
  - negotiation.keepalive_rounds=17
  - negotiation.dual_step_scale="fixed"
  - negotiation.dual_step_gain=1.4691308964472913
  - negotiation.own_plan="transmitted"
  - controller.kappa=113.06421771142936
  - controller.gamma=1.153772882422994
  - controller.cone_margin_deg_per_s=4.527040240966824
  - network.queue_policy="replace"
- trial: 40
  t_dock_s: 25.3
  wire_bits_per_s: 3743.6
  set:
  - 'network.encoding={"kind": "quantised", "knots": 10, "position": {"range": 20.475, "bits": 9}, "heading": {"range": 3.141592653589793, "bits": 12}}'
  - 'network.mac={"kind": "tdma", "max_range_m": 20, "cycle_quantum_ms": null}'
  - negotiation.protocol="delay_tolerant"
  - negotiation.rounds_per_step=1
  - negotiation.send_period_rounds=4
  - negotiation.send_threshold_m=0.05
  - negotiation.keepalive_rounds=14
  - negotiation.dual_step_scale="fixed"
  - negotiation.dual_step_gain=1.1218860889389632
  - negotiation.own_plan="transmitted"
  - controller.kappa=99.37486421243922
  - controller.gamma=1.6029151733199034
  - controller.cone_margin_deg_per_s=4.907349128566484
  - network.queue_policy="replace"
