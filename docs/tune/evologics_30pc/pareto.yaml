# cosim tune: the trials within limits in every seed that no other beats in both t_dock and wire rate;
# each runs as `cosim run SCENARIO --set ...` with the tuning's own --set (the modem) first
pareto:
- trial: 32
  t_dock_s: 34.1
  wire_bits_per_s: 3200.0
  set:
  - 'network.encoding={"kind": "quantised", "knots": 12, "position": {"range": 20.475, "bits": 10}, "heading": {"range": 3.141592653589793, "bits": 12}}'
  - 'network.mac={"kind": "tdma", "max_range_m": 20, "cycle_quantum_ms": null}'
  - negotiation.protocol="delay_tolerant"
  - negotiation.rounds_per_step=1
  - negotiation.send_period_rounds=4
  - negotiation.send_threshold_m=0.05
  - negotiation.keepalive_rounds=12
  - negotiation.dual_step_scale="fixed"
  - negotiation.dual_step_gain=1.2570311418194564
  - negotiation.own_plan="transmitted"
  - controller.kappa=56.05625201724614
  - controller.gamma=1.0853369229731193
  - controller.cone_margin_deg_per_s=4.176313958948169
  - network.queue_policy="replace"
- trial: 44
  t_dock_s: 30.55
  wire_bits_per_s: 3410.0
  set:
  - 'network.encoding={"kind": "quantised", "knots": 11, "position": {"range": 20.475, "bits": 10}, "heading": {"range": 3.141592653589793, "bits": 13}}'
  - 'network.mac={"kind": "tdma", "max_range_m": 20, "cycle_quantum_ms": null}'
  - negotiation.protocol="delay_tolerant"
  - negotiation.rounds_per_step=1
  - negotiation.send_period_rounds=4
  - negotiation.send_threshold_m=0.05
  - negotiation.keepalive_rounds=10
  - negotiation.dual_step_scale="fixed"
  - negotiation.dual_step_gain=1.6538371383717794
  - negotiation.own_plan="transmitted"
  - controller.kappa=100.94076231349538
  - controller.gamma=0.874274339046833
  - controller.cone_margin_deg_per_s=4.709512682809151
  - network.queue_policy="replace"
- trial: 40
  t_dock_s: 28.9
  wire_bits_per_s: 3456.0
  set:
  - 'network.encoding={"kind": "quantised", "knots": 12, "position": {"range": 20.475, "bits": 10}, "heading": {"range": 3.141592653589793, "bits": 12}}'
  - 'network.mac={"kind": "tdma", "max_range_m": 20, "cycle_quantum_ms": null}'
  - negotiation.protocol="delay_tolerant"
  - negotiation.rounds_per_step=1
  - negotiation.send_period_rounds=4
  - negotiation.send_threshold_m=0.05
  - negotiation.keepalive_rounds=10
  - negotiation.dual_step_scale="fixed"
  - negotiation.dual_step_gain=1.9225873301531955
  - negotiation.own_plan="transmitted"
  - controller.kappa=109.21821332049005
  - controller.gamma=0.8132141492506517
  - controller.cone_margin_deg_per_s=4.168013256131662
  - network.queue_policy="replace"
- trial: 51
  t_dock_s: 28.85
  wire_bits_per_s: 3785.5
  set:
  - 'network.encoding={"kind": "quantised", "knots": 11, "position": {"range": 20.475, "bits": 10}, "heading": {"range": 3.141592653589793, "bits": 13}}'
  - 'network.mac={"kind": "tdma", "max_range_m": 20, "cycle_quantum_ms": null}'
  - negotiation.protocol="delay_tolerant"
  - negotiation.rounds_per_step=1
  - negotiation.send_period_rounds=4
  - negotiation.send_threshold_m=0.05
  - negotiation.keepalive_rounds=8
  - negotiation.dual_step_scale="fixed"
  - negotiation.dual_step_gain=1.5779829235317084
  - negotiation.own_plan="transmitted"
  - controller.kappa=88.151748983621
  - controller.gamma=0.6405874455028526
  - controller.cone_margin_deg_per_s=4.69662119336575
  - network.queue_policy="replace"
