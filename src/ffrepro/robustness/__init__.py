"""The robustness study (``python -m ffrepro -m experiment=robustness``): each claim's verdict
across generated maps and master seeds at the default settings, and as a function of the choices
the paper did not publish, one factor at a time.

- :mod:`~ffrepro.robustness.grid`: the study's jobs from the config's ``study`` section (expanded
  by the ``hydra/sweeper=study`` plugin into one multirun);
- :mod:`~ffrepro.robustness.verdicts`: the jobs grouped per map and factor level, judged by the
  same functions as a single sweep's report, and counted;
- :mod:`~ffrepro.robustness.report`: ``reports/robustness/`` (claims.csv, summary.md, the figure,
  README.md, run.json);
- :mod:`~ffrepro.robustness.callback`: the sweep's callback (jobs done of total with an ETA; the
  study's report in place of the single-sweep one).
"""
