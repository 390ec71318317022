# cosim tune: the trials within limits in every seed that no other beats in both t_dock and wire rate;
# each runs as `cosim run SCENARIO --set ...` with the tuning's own --set (the modem) first
pareto:
- trial: 34
  t_dock_s: 38.05
  wire_bits_per_s: 2980.0
  set:
  - 'network.encoding={"kind": "quantised", "knots": 10, "position": {"range": 20.475, "bits": 10}, "heading": {"range": 3.141592653589793, "bits": 14}}'
  - 'network.mac={"cycle_quantum_ms": null, "kind": "tdma", "max_range_m": 20}'
  - negotiation.protocol="delay_tolerant"
  - negotiation.rounds_per_step=1
  - negotiation.send_period_rounds=4
  - negotiation.send_threshold_m=0.05
  - negotiation.keepalive_rounds=15
  - negotiation.dual_step_scale="fixed"
  - negotiation.dual_step_gain=1.8676452334428748
  - negotiation.own_plan="transmitted"
  - controller.kappa=63.81263724866258
  - controller.gamma=0.5057751497828155
  - controller.cone_margin_deg_per_s=4.548747828623957
  - network.queue_policy="replace"
- trial: 29
  t_dock_s: 35.8
  wire_bits_per_s: 3119.1
  set:
  - 'network.encoding={"kind": "quantised", "knots": 10, "position": {"range": 20.475, "bits": 10}, "heading": {"range": 3.141592653589793, "bits": 14}}'
  - 'network.mac={"cycle_quantum_ms": null, "kind": "tdma", "max_range_m": 20}'
  - negotiation.protocol="delay_tolerant"
  - negotiation.rounds_per_step=1
  - negotiation.send_period_rounds=4
  - negotiation.send_threshold_m=0.05
  - negotiation.keepalive_rounds=12
  - negotiation.dual_step_scale="fixed"
  - negotiation.dual_step_gain=1.9324877650347647
  - negotiation.own_plan="transmitted"
  - controller.kappa=51.60711458046473
  - controller.gamma=0.5888563646496703
  - controller.cone_margin_deg_per_s=4.659389709590316
  - network.queue_policy="replace"
- trial: 22
  t_dock_s: 31.0
  wire_bits_per_s: 3564.3
  set:
  - 'network.encoding={"kind": "quantised", "knots": 12, "position": {"range": 20.475, "bits": 10}, "heading": {"range": 3.141592653589793, "bits": 13}}'
  - 'network.mac={"cycle_quantum_ms": null, "kind": "tdma", "max_range_m": 20}'
  - negotiation.protocol="delay_tolerant"
  - negotiation.rounds_per_step=2
  - negotiation.send_period_rounds=4
  - negotiation.send_threshold_m=0.05
  - negotiation.keepalive_rounds=20
  - negotiation.dual_step_scale="fixed"
  - negotiation.dual_step_gain=1.401974198622561
  - negotiation.own_plan="transmitted"
  - controller.kappa=43.242237390565386
  - controller.gamma=0.5885174893850578
  - controller.cone_margin_deg_per_s=4.9392189547419685
  - network.queue_policy="replace"
- trial: 52
  t_dock_s: 30.2
  wire_bits_per_s: 4628.9
  set:
  - 'network.encoding={"kind": "quantised", "knots": 10, "position": {"range": 20.475, "bits": 10}, "heading": {"range": 3.141592653589793, "bits": 14}}'
  - 'network.mac={"cycle_quantum_ms": null, "kind": "tdma", "max_range_m": 20}'
  - negotiation.protocol="delay_tolerant"
  - negotiation.rounds_per_step=2
  - negotiation.send_period_rounds=4
  - negotiation.send_threshold_m=0.05
  - negotiation.keepalive_rounds=11
  - negotiation.dual_step_scale="fixed"
  - negotiation.dual_step_gain=1.0409207950115065
  - negotiation.own_plan="transmitted"
  - controller.kappa=65.36151556587225
  - controller.gamma=0.34886879730943976
  - controller.cone_margin_deg_per_s=4.761909014499187
  - network.queue_policy="replace"
- trial: 58
  t_dock_s: 26.25
  wire_bits_per_s: 5319.8
  set:
  - 'network.encoding={"kind": "quantised", "knots": 8, "position": {"range": 20.475, "bits": 10}, "heading": {"range": 3.141592653589793, "bits": 14}}'
  - 'network.mac={"cycle_quantum_ms": null, "kind": "tdma", "max_range_m": 20}'
  - negotiation.protocol="delay_tolerant"
  - negotiation.rounds_per_step=2
  - negotiation.send_period_rounds=4
  - negotiation.send_threshold_m=0.05
  - negotiation.keepalive_rounds=7
  - negotiation.dual_step_scale="fixed"
  - negotiation.dual_step_gain=1.0420629999554059
  - negotiation.own_plan="transmitted"
  - controller.kappa=57.372966201192945
  - controller.gamma=0.4421984656372796
  - controller.cone_margin_deg_per_s=4.81405684093892
  - network.queue_policy="replace"
