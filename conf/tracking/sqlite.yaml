# MLflow, embedded: SQLite at an absolute path, artifacts beside it. MLFLOW_TRACKING_URI overrides.
root: ${oc.env:FFREPRO_HOME,${hydra:runtime.cwd}/mlflow}
experiment: ffrepro
