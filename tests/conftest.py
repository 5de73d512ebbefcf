import os

os.environ.setdefault("MLFLOW_ENABLE_TELEMETRY", "false")
