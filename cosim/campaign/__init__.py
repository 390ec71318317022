"""Campaigns: a scenario swept over config paths, run in parallel (local processes or Dask), reported.

:mod:`~cosim.campaign.spec` (the file), :mod:`~cosim.campaign.runner` (running it),
:mod:`~cosim.campaign.worker` (one run), :mod:`~cosim.campaign.store` (the folder),
:mod:`~cosim.campaign.executors` (where runs execute), :mod:`~cosim.campaign.report`.
"""
