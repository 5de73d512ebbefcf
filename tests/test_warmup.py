"""Compile ahead (``python -m ffrepro.warmup``): what it compiles is what a job runs."""

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

import ffrepro

COLD = "import ffrepro; from ffrepro import warmup; print(warmup.cold())"


def _env(tmp_path, **extra) -> dict:
    env = {k: v for k, v in os.environ.items() if k not in ("MLFLOW_TRACKING_URI", "FFREPRO_STORE")}
    return env | {"NUMBA_CACHE_DIR": str(tmp_path / "numba"), "MLFLOW_DISABLE_TELEMETRY": "true"
                  } | extra  # fmt: skip


def _run(args, tmp_path, **extra) -> subprocess.CompletedProcess:
    out = subprocess.run([sys.executable, *args], cwd=tmp_path, env=_env(tmp_path, **extra),
                         capture_output=True, text=True, timeout=900)  # fmt: skip
    assert out.returncode == 0, out.stdout[-2000:] + out.stderr[-2000:]
    return out


def test_the_warmups_job_is_a_valid_config_of_a_few_episodes(make_cfg):
    """The small job whose steps compile the loops passes the config checks a job's config does,
    and pretrains 2 x 10 + 10 episodes (the curriculum on, as the paper's)."""
    from ffrepro.config import validate
    from ffrepro.drivers.pretraining import PretrainSettings
    from ffrepro.warmup import SMALL

    cfg = make_cfg(*SMALL)
    validate(cfg)
    settings = PretrainSettings.from_config(cfg.curriculum, cfg.model, cfg.qlearning)
    assert settings.curriculum and settings.episodes == 30 and cfg.env.map == "lake12"


@pytest.mark.slow
def test_after_the_warmup_a_job_compiles_nothing(tmp_path):
    """On an empty Numba cache the warm-up compiles both halves; a job of each curriculum (the
    small lake: the same types as the paper's), one of them with a reading off its default (the
    other runtime loop), then loads every loop from the cache and saves none (Numba's
    NUMBA_DEBUG_CACHE says which)."""
    assert _run(["-c", COLD], tmp_path).stdout.strip() == "True"
    _run(["-m", "ffrepro.warmup"], tmp_path)
    assert _run(["-c", COLD], tmp_path).stdout.strip() == "False"
    # the same code in another folder (a second clone): Numba files it apart, so it is cold
    elsewhere = tmp_path / "clone"
    shutil.copytree(Path(ffrepro.__file__).parent, elsewhere / "ffrepro",
                    ignore=shutil.ignore_patterns("__pycache__"))  # fmt: skip
    clone = _run(["-c", COLD + "; print(ffrepro.__file__)"], tmp_path, PYTHONPATH=str(elsewhere))
    assert clone.stdout.split() == ["True", str(elsewhere / "ffrepro" / "__init__.py")]
    job = ["-m", "ffrepro", "experiment=smoke", "tests=1", "report.fig9_episodes_per_period=5",
           f"paths.store={tmp_path / 'store'}"]  # fmt: skip
    runs = [(["curriculum=on"], "steps_defaults"),
            (["curriculum=off", "model.keep_cut_short=true"], "steps_switched")]  # fmt: skip
    for overrides, loop in runs:
        out = _run([*job, *overrides], tmp_path, NUMBA_DEBUG_CACHE="1")
        saved = [line for line in out.stdout.splitlines() if "[cache] data saved" in line]
        loaded = [line for line in out.stdout.splitlines() if "[cache] data loaded" in line]
        assert not saved, saved
        assert any(f"runtime_steps.locals.{loop}-" in line for line in loaded), loop
        assert any("pretrain_steps" in line for line in loaded)
