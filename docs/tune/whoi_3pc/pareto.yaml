# cosim tune: the trials within limits in every seed that no other beats in both t_dock and wire rate;
# each runs as `cosim run SCENARIO --set ...` with the tuning's own --set (the modem) first
pareto:
- trial: 59
  t_dock_s: 37.15
  wire_bits_per_s: 1438.7
  set:
  - 'network.encoding={"kind": "quantised", "knots": 3, "position": {"range": 20.475, "bits": 12}, "heading": {"range": 3.141592653589793, "bits": 12}}'
  - 'network.mac={"kind": "csma", "backoff_ms": 41.71641281139674}'
  - 'negotiation={"protocol": "paper"}'
  - controller.L=5
  - controller.kappa=32.16969668504742
  - controller.gamma=1.2700023447095719
  - controller.cone_margin_deg_per_s=0.4174013896567141
  - network.queue_policy="drop_tail"
- trial: 38
  t_dock_s: 35.9
  wire_bits_per_s: 2206.4
  set:
  - 'network.encoding={"kind": "quantised", "knots": 3, "position": {"range": 20.475, "bits": 13}, "heading": {"range": 3.141592653589793, "bits": 12}}'
  - 'network.mac={"kind": "csma", "backoff_ms": 13.867642620032303}'
  - 'negotiation={"protocol": "paper"}'
  - controller.L=11
  - controller.kappa=42.5407428026294
  - controller.gamma=1.3970309308244604
  - controller.cone_margin_deg_per_s=0.00668986072825991
  - network.queue_policy="drop_tail"
