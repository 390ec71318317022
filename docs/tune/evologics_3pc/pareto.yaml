# cosim tune: the trials within limits in every seed that no other beats in both t_dock and wire rate
pareto:
- trial: 17
  t_dock_s: 32.6
  wire_bits_per_s: 2865.6
  set:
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
  - network.encoding.knots=5
  - network.encoding.position.bits=12
  - network.encoding.heading.bits=11
  - network.mac.kind="tdma"
  - network.mac.cycle_quantum_ms=null
  - network.queue_policy="replace"
- trial: 21
  t_dock_s: 25.5
  wire_bits_per_s: 3600.0
  set:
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
  - network.encoding.knots=3
  - network.encoding.position.bits=13
  - network.encoding.heading.bits=8
  - network.mac.kind="tdma"
  - network.mac.cycle_quantum_ms=100
  - network.queue_policy="replace"
