# MLflow, embedded: SQLite at an absolute path, artifacts beside it. MLFLOW_TRACKING_URI overrides.
#   mlflow ui --backend-store-uri sqlite:///$PWD/mlflow/mlflow.db
root: ${oc.env:FFREPRO_MLFLOW,${hydra:runtime.cwd}/mlflow}
experiment: ffrepro
episodes_per_point: 20   # the per-episode MLflow series: one point per 20 episodes (their mean)
