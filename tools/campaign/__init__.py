"""Monte Carlo campaigns (``freeflyer campaign``) on Dask distributed, one module per stage.

* :mod:`tools.campaign.spec`: the campaign file, its dispersions, each run's inputs;
* :mod:`tools.campaign.surface`: points on the robot's outer contact surface;
* :mod:`tools.campaign.run`: one run on a worker (the one-process loop, its bag, its figures);
* :mod:`tools.campaign.engine`: the runs on Dask, the results as they arrive, resume;
* :mod:`tools.campaign.report`: per-body statistics, ``report.md`` and its figures.
"""
