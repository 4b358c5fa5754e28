"""The analysis of a recorded run (``freeflyer analyze``), one stage per module.

* :mod:`tools.analysis.load`: bag -> :class:`~tools.analysis.load.Run`, the
  time series the analysis reads, and the configuration it needs;
* :mod:`tools.analysis.metrics`: the metrics as dataclasses (their definitions
  in its docstring) and ``metrics.json``;
* :mod:`tools.analysis.thrusters`: the thrusters' part of the m_ext,c residual (Fig. 8);
* :mod:`tools.analysis.figures`: the paper's figures;
* :mod:`tools.analysis.report`: ``report.md`` and the terminal summary;
* :mod:`tools.analysis.command`: the whole chain and the ``freeflyer analyze`` subcommand.
"""
