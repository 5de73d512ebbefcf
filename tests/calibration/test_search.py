"""The calibration search: a stopped search resumes without counting a trial twice; the smoke
search end to end (its report, MLflow's runs), interrupted and continued."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import optuna
import pytest
from omegaconf import OmegaConf
from optuna.distributions import CategoricalDistribution
from optuna.trial import TrialState

from ffrepro.calibration.search import Search, complete

DIST = {"x": CategoricalDistribution([1, 2, 3])}


def test_a_stopped_trial_fails_and_its_reading_runs_again_once():
    study = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=0))
    study.enqueue_trial({"x": 2})
    study.enqueue_trial({"x": 3})
    done = study.ask(DIST)
    study.tell(done, 0.5)
    stopped = study.ask(DIST)  # RUNNING when its search was stopped (kill -9)
    assert stopped.params == {"x": 3}
    Search.recover(study)
    assert study.trials[stopped.number].state == TrialState.FAIL
    waiting = study.get_trials(states=(TrialState.WAITING,))
    assert [t.system_attrs["fixed_params"] for t in waiting] == [{"x": 3}]
    Search.recover(study)  # a second resume queues it no second time
    assert len(study.get_trials(states=(TrialState.WAITING,))) == 1
    again = study.ask(DIST)
    assert again.params == {"x": 3} and not study.get_trials(states=(TrialState.WAITING,))
    study.tell(again, 0.25)
    assert complete(study) == 2 and study.best_value == 0.25


def test_a_search_that_cannot_start_stops_in_one_line_before_its_parent_run(
    make_cfg, capsys, monkeypatch
):
    from ffrepro.calibration.callback import CalibrationCallback
    from ffrepro.sweep import SweepCallback

    def opened(*args, **kwargs):
        raise AssertionError("the sweep's start (its parent run) was reached")

    monkeypatch.setattr(SweepCallback, "on_multirun_start", opened)
    cfg = make_cfg("experiment=calibration", "calibration.trials=0")
    with pytest.raises(SystemExit) as stopped:
        CalibrationCallback().on_multirun_start(cfg)
    assert stopped.value.code == 2
    assert capsys.readouterr().err == (
        "ffrepro: calibration.trials=0: must be an integer in [1, 10000]\n"
    )


def _sigint_default():
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def run_search(cwd: Path, *overrides, wait=True):
    env = os.environ | {"FFREPRO_STORE": str(cwd / "store")}
    args = [sys.executable, "-m", "ffrepro", "-m", "experiment=calibration_smoke", *overrides]
    proc = subprocess.Popen(args, cwd=cwd, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, preexec_fn=_sigint_default)
    if wait:
        out, _ = proc.communicate(timeout=1200)
        assert proc.returncode == 0, out[-3000:]
        return out
    return proc


def stored_trials(cwd: Path, name="calibration_smoke"):
    return optuna.load_study(study_name=name,
                             storage=f"sqlite:///{cwd}/store/calibration/{name}.db").trials


@pytest.mark.slow
def test_interrupted_search_continues_the_same_study(tmp_path):
    args = ("calibration.trials=3", "calibration.batch_trials=1")
    proc = run_search(tmp_path, *args, wait=False)
    lines, first_done = [], False
    for line in proc.stdout:  # once a trial is done, stop it while the next trial's jobs run
        lines.append(line)
        first_done = first_done or line.startswith("calibration: 1 of 3 trials done")
        if first_done and "Launching" in line:
            time.sleep(1)
            proc.send_signal(signal.SIGINT)
            break
    proc.communicate(timeout=300)
    assert proc.returncode != 0, "".join(lines)[-2000:]
    first = stored_trials(tmp_path)
    kept = [(t.number, t.value) for t in first if t.state == TrialState.COMPLETE]
    stopped = [t for t in first if t.state != TrialState.COMPLETE]
    assert kept and len(kept) < 3
    assert stopped and all(t.state == TrialState.FAIL for t in stopped)

    out = run_search(tmp_path, *args)
    trials = stored_trials(tmp_path)
    done = [t for t in trials if t.state == TrialState.COMPLETE]
    assert len(done) == 3, out[-2000:]  # the first run's trials count, once each
    assert [(t.number, t.value) for t in done[:len(kept)]] == kept
    # each stopped reading ran again, once, before any new one
    again = trials[len(first):len(first) + len(stopped)]
    assert [t.params for t in again] == [t.params for t in stopped]
    assert [t.state for t in again] == [TrialState.COMPLETE] * len(stopped)
    report = json.loads((tmp_path / "reports" / "calibration_smoke" / "run.json").read_text())
    assert report["trials"] == 3 and report["maps_held_out"] == ["2"]


@pytest.mark.slow
def test_smoke_search_end_to_end(tmp_path):
    from mlflow.tracking import MlflowClient

    out = run_search(tmp_path)
    assert "calibration: 3 of 3 trials done" in out
    report = tmp_path / "reports" / "calibration_smoke"
    summary = (report / "summary.md").read_text().splitlines()
    assert summary[2].startswith("**The closest reading found is within a mean factor of")
    rows = (report / "trials.csv").read_text().splitlines()
    assert len(rows) == 1 + 3 and all(",COMPLETE," in r for r in rows[1:])
    assert (report / "calibration.png").stat().st_size > 0
    run = json.loads((report / "run.json").read_text())
    assert (run["tests"], run["heldout_tests"]) == (2, 3)
    tests = {OmegaConf.load(c).calibration.part: OmegaConf.load(c).tests
             for c in tmp_path.glob("multirun/*/*/*/config.yaml")}  # fmt: skip
    assert tests == {"fit": 2, "heldout_defaults": 3, "heldout_best": 3}
    # the best reading runs as a config group, and sets what best.yaml says
    best = subprocess.run(
        [sys.executable, "-m", "ffrepro", "--config-dir", str(report), "--cfg", "job",
         "experiment=smoke", "+reading=best"],
        cwd=tmp_path, capture_output=True, text=True)  # fmt: skip
    assert best.returncode == 0, best.stderr
    reading = OmegaConf.load(report / "reading" / "best.yaml")
    composed = OmegaConf.create(best.stdout)
    assert reading.fear_field.n_steps in (1, 100)
    for section, values in reading.items():
        for key, value in values.items():
            assert composed[section][key] == value, (section, key)
    client = MlflowClient(f"sqlite:///{tmp_path}/mlflow/mlflow.db")
    experiment = client.get_experiment_by_name("ffrepro")
    runs = client.search_runs([experiment.experiment_id])
    parent = [r for r in runs if r.data.tags.get("kind") == "sweep"]
    trials = [r for r in runs if r.data.tags.get("kind") == "calibration_trial"]
    assert len(parent) == 1 and len(trials) == 3
    assert all(r.data.tags["mlflow.parentRunId"] == parent[0].info.run_id for r in trials)
    tagged = [r for r in trials if r.data.tags.get("best") == "true"]
    assert len(tagged) == 1
    assert tagged[0].data.tags["trial"] == parent[0].data.tags["best/trial"]
    assert set(tagged[0].data.metrics) >= {"distance", "log_ratio/q/off"}
