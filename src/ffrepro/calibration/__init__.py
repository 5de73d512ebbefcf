"""The calibration search (``python -m ffrepro -m experiment=calibration``): how close can any
reading of the paper get to its Table 2?

- :mod:`.space`: the readings searched (``calibration.space``), a trial's overrides;
- :mod:`.objective`: Table 2's 8 cells pooled over maps, the distance to the paper's (mean
  |log10(ours / paper)|), §8.2's exploration share;
- :mod:`.search`: the Optuna study (ask/tell, SQLite in the result store) driven through the
  configured Hydra launcher, then the held-out check;
- :mod:`.report`: ``reports/calibration/``.

``src/hydra_plugins/ffrepro_calibration/`` is the sweeper that runs :func:`.search.run`.
"""
