"""Configuration: YAML files validated by pydantic, ``--set`` overrides, errors that name the field.

:mod:`~cosim.config.base` (what every file shares), :mod:`~cosim.config.scenario`
(a closed-loop scenario), :mod:`~cosim.config.actuation` (its thruster path and
telemetry), :mod:`~cosim.config.hil` (a ``hil_configs/*.yaml`` file).
"""
