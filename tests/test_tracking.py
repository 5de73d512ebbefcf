"""Where MLflow writes: the configured store, however many times a process sets it up."""

import pytest
from mlflow.tracking import MlflowClient
from omegaconf import OmegaConf

from ffrepro import tracking


@pytest.mark.skipif(bool(tracking.USER_URI), reason="MLFLOW_TRACKING_URI set by the user")
def test_each_setup_uses_its_own_root_and_keeps_artifacts_beside_the_database(tmp_path):
    for name in ("a", "b"):  # set_tracking_uri exports MLFLOW_TRACKING_URI after the first one
        cfg = OmegaConf.create({"root": str(tmp_path / name), "experiment": f"exp_{name}"})
        experiment_id = tracking.setup(cfg)
        experiment = MlflowClient().get_experiment(experiment_id)
        assert experiment.artifact_location == (tmp_path / name / "artifacts").as_uri()
        assert (tmp_path / name / "mlflow.db").exists()
