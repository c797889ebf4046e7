"""Reporting: a study's saved results read back, and what is drawn from them.

The top layer of the package below the command line: it reads what :mod:`gazefg.study` wrote and
nothing below imports it.

- :mod:`.results` — :func:`load_results`: the resolved config, scenarios, summary and step tables
  (numpy arrays per run, read column by column); :func:`load_steps`: the step table as a pandas
  DataFrame; :func:`write_steps_csv`: the step table as ``OUT/steps.csv`` too;
- :mod:`.tables` — the summary per scenario, policy and estimator (terminal, CSV, Markdown);
- :mod:`.figures` — trajectories, entropy and camera modes (the paper's figures);
- :mod:`.compare` — the estimator comparison (consistency, error, visits, cost);
- :mod:`.bullet` — what a pybullet study adds: the detector table and an image strip.
"""

from .results import Group, Results, load_results, load_steps, write_steps_csv

__all__ = ["Group", "Results", "load_results", "load_steps", "write_steps_csv"]
