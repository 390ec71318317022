"""``cosim tune``: search the negotiation settings that dock over the user's modem within the limits (DESIGN section 10).

:mod:`cosim.tune.space` (what is searched), :mod:`cosim.tune.evaluate` (a
trial's runs over K seeds and their verdict), :mod:`cosim.tune.study` (the
Optuna study, its driver on the campaign executors, resume),
:mod:`cosim.tune.outputs` (trials.parquet, best.yaml, pareto.yaml, report.md).
"""
