# cosim tune: the trials within limits in every seed that no other beats in both t_dock and wire rate;
# each runs as `cosim run SCENARIO --set ...` with the tuning's own --set (the modem) first
pareto:
- trial: 104
  t_dock_s: 29.8
  wire_bits_per_s: 1253.3
  set:
  - 'network.encoding={"kind": "quantised", "knots": 4, "position": {"range": 20.475, "bits": 14}, "heading": {"range": 3.141592653589793, "bits": 10}}'
  - 'network.mac={"kind": "tdma", "max_range_m": 20, "cycle_quantum_ms": 100}'
  - negotiation.protocol="delay_tolerant"
  - negotiation.rounds_per_step=1
  - negotiation.send_period_rounds=1
  - negotiation.send_threshold_m=null
  - negotiation.dual_step_scale="elapsed"
  - negotiation.dual_step_gain=0.562457241876867
  - negotiation.max_dual_step_scale=5.564384381922805
  - negotiation.own_plan="transmitted"
  - controller.kappa=82.39429139632567
  - controller.gamma=1.0366480951535477
  - controller.cone_margin_deg_per_s=1.1951669795126674
  - network.queue_policy="replace"
- trial: 118
  t_dock_s: 27.85
  wire_bits_per_s: 1257.7
  set:
  - 'network.encoding={"kind": "quantised", "knots": 4, "position": {"range": 20.475, "bits": 14}, "heading": {"range": 3.141592653589793, "bits": 11}}'
  - 'network.mac={"kind": "tdma", "max_range_m": 20, "cycle_quantum_ms": 100}'
  - negotiation.protocol="delay_tolerant"
  - negotiation.rounds_per_step=1
  - negotiation.send_period_rounds=2
  - negotiation.send_threshold_m=0.05
  - negotiation.keepalive_rounds=7
  - negotiation.dual_step_scale="elapsed"
  - negotiation.dual_step_gain=0.32115194542335
  - negotiation.max_dual_step_scale=7.992108370813442
  - negotiation.own_plan="transmitted"
  - controller.kappa=85.75843761452542
  - controller.gamma=1.0114741863945966
  - controller.cone_margin_deg_per_s=1.022943521760057
  - network.queue_policy="replace"
- trial: 78
  t_dock_s: 27.45
  wire_bits_per_s: 1328.0
  set:
  - 'network.encoding={"kind": "quantised", "knots": 3, "position": {"range": 20.475, "bits": 13}, "heading": {"range": 3.141592653589793, "bits": 10}}'
  - 'network.mac={"kind": "tdma", "max_range_m": 20, "cycle_quantum_ms": 100}'
  - negotiation.protocol="delay_tolerant"
  - negotiation.rounds_per_step=1
  - negotiation.send_period_rounds=1
  - negotiation.send_threshold_m=null
  - negotiation.dual_step_scale="elapsed"
  - negotiation.dual_step_gain=0.6862950669990795
  - negotiation.max_dual_step_scale=4.517076007487076
  - negotiation.own_plan="transmitted"
  - controller.kappa=92.30494416485854
  - controller.gamma=0.6376624300316498
  - controller.cone_margin_deg_per_s=0.775073416588663
  - network.queue_policy="replace"
- trial: 89
  t_dock_s: 27.2
  wire_bits_per_s: 1373.3
  set:
  - 'network.encoding={"kind": "quantised", "knots": 5, "position": {"range": 20.475, "bits": 14}, "heading": {"range": 3.141592653589793, "bits": 10}}'
  - 'network.mac={"kind": "tdma", "max_range_m": 20, "cycle_quantum_ms": 100}'
  - negotiation.protocol="delay_tolerant"
  - negotiation.rounds_per_step=1
  - negotiation.send_period_rounds=1
  - negotiation.send_threshold_m=null
  - negotiation.dual_step_scale="elapsed"
  - negotiation.dual_step_gain=0.5183221624257631
  - negotiation.max_dual_step_scale=3.2970047191648195
  - negotiation.own_plan="transmitted"
  - controller.kappa=86.7783779713319
  - controller.gamma=1.1311978098470261
  - controller.cone_margin_deg_per_s=0.8118154190470922
  - network.queue_policy="replace"
