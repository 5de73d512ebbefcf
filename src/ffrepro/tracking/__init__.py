"""MLflow tracking (method §10, issues 4 and 13), in parts; call sites import the part they use.

- :mod:`~ffrepro.tracking.records`: what a job and a sweep log, as typed records, and the names
  they go under (docs/mlflow.md lists them);
- :mod:`~ffrepro.tracking.runs`: the store, the runs and what goes into them (the only module of
  ffrepro that imports MLflow);
- :mod:`~ffrepro.tracking.provenance`: the git commit and the package versions;
- :mod:`~ffrepro.tracking.reaping`: process identity, runs of dead processes, of killed workers
  and of SLURM jobs;
- :mod:`~ffrepro.tracking.interrupts`: SIGINT and SIGTERM, :class:`~.interrupts.Stopped`, and the
  process's state of interrupts.
"""
