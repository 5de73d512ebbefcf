"""The Hydra app: configs compose, the map stage runs, bad input stops with a one-line message."""

import re
import subprocess
import sys

import pytest

from ffrepro.config import ConfigError, validate


def run_cli(*overrides, cwd):
    return subprocess.run(
        [sys.executable, "-m", "ffrepro", *overrides],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=120,
    )


def test_default_config_is_the_papers(make_cfg):
    cfg = make_cfg()
    assert cfg.env.map == "lake100" and cfg.tests == 50
    assert [list(p) for p in cfg.schedule.periods] == [[s, 300] for s in (0, 1, 0, 2, 0, 3, 0)]
    assert sorted(cfg.agent.variants) == ["adaptive", "fear_field", "q", "shielded"]
    assert cfg.curriculum.enabled is True
    assert (cfg.qlearning.alpha, cfg.qlearning.gamma) == (0.4, 0.999)


@pytest.mark.parametrize("name", ["on", "off"])
def test_curriculum_options_are_files_not_booleans(make_cfg, name):
    cfg = make_cfg(f"curriculum={name}")
    assert cfg.curriculum.enabled is (name == "on")


def test_schedule_override_from_command_line_and_overlays(make_cfg):
    cfg = make_cfg("schedule.periods=[[0,50],[3,50]]")
    assert [list(p) for p in cfg.schedule.periods] == [[0, 50], [3, 50]]
    smoke = make_cfg("experiment=smoke")
    assert smoke.env.map == "lake12" and smoke.tests == 2
    assert make_cfg("debug=default").tests == 1


def test_map_stage_writes_png_and_prints_the_map(tmp_path):
    out = run_cli("stage=map", "env=lake12", f"hydra.run.dir={tmp_path}/run", cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    assert (tmp_path / "run" / "map.png").stat().st_size > 1000
    rows = [line for line in out.stdout.splitlines() if line and set(line) <= set("SFHG")]
    assert len(rows) == 12 and rows[0].startswith("S") and rows[-1].endswith("G")
    assert (tmp_path / "run" / "ffrepro.log").exists()  # hydra.job.name, not __main__


@pytest.mark.parametrize(
    "override, message",
    [
        (
            "env.map=/no/such/lake.txt",
            "env.map='/no/such/lake.txt': /no/such/lake.txt: no such map",
        ),
        ("schedule.periods=[[5,10]]", "slip 5 is not allowed (0..3)"),
        ("schedule.periods=[[0,0]]", "episodes 0 must be >= 1"),
        ("schedule.periods=[]", "schedule.periods is empty"),
        ("tests=0", "tests=0: must be an integer >= 1"),
        ("qlearning.alpha=1.5", "qlearning.alpha=1.5: must be a number in (0.0, 1.0]"),
        ("stage=nope", "stage='nope': allowed stages are"),
        ("metrics.convergence_window=0", "metrics.convergence_window=0: must be an integer in"),
        ("curriculum.dense_reward=sparkly", "curriculum.dense_reward='sparkly': allowed are"),
    ],
)
def test_invalid_config_is_refused_naming_the_key(make_cfg, override, message):
    with pytest.raises(ConfigError, match=re.escape(message)):
        validate(make_cfg(override))


def test_invalid_config_stops_the_command_with_one_line(tmp_path):
    """The command's side of the cases above (one process for all: each starts Python anew)."""
    out = run_cli("schedule.periods=[[5,10]]", f"hydra.run.dir={tmp_path}/run", cwd=tmp_path)
    assert out.returncode == 2
    assert "slip 5 is not allowed (0..3)" in out.stderr
    assert "Traceback" not in out.stderr
    assert len(out.stderr.strip().splitlines()) == 1


def test_bad_map_file_names_file_and_line(tmp_path):
    bad = tmp_path / "bad.txt"
    bad.write_text("SFFF\nFFQF\nFFFF\nFFFG\n")
    out = run_cli(f"env.map={bad}", f"hydra.run.dir={tmp_path}/run", cwd=tmp_path)
    assert out.returncode == 2
    assert f"{bad}:2: unknown letter 'Q'" in out.stderr


def test_unknown_agent_names_the_group_and_its_options(tmp_path):
    out = run_cli("agent=nope", f"hydra.run.dir={tmp_path}/run", cwd=tmp_path)
    assert out.returncode != 0
    assert "agent/nope" in out.stderr and "Available options in 'agent'" in out.stderr
    for name in ("all", "q", "shielded", "fear_field", "adaptive"):
        assert name in out.stderr


@pytest.mark.parametrize("override, says", [
    ("tests=[", "invalid override 'tests=[': no viable alternative at input '['"),
    ("report.name=a\nb", "invalid override 'report.name=a\\nb': "),
    ("env=nope", "In 'config': Could not find 'env/nope' (Available options in 'env': generated"),
    ("hydra.run.dir=/dev/null/x", "/dev/null/x: Not a directory"),
])  # fmt: skip
def test_hydras_own_errors_end_in_one_line(tmp_path, override, says):
    """A syntax error, a group option that does not exist, a run folder that cannot be made
    (the probe's: Hydra's lines of help and HYDRA_FULL_ERROR, or a traceback)."""
    out = run_cli(override, cwd=tmp_path)
    assert out.returncode != 0 and "Traceback" not in out.stderr
    lines = out.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"ffrepro: {says}"), out.stderr


def test_a_variant_with_fear_field_but_no_shield_is_rejected(tmp_path):
    out = run_cli("agent=q", "agent.variants.q.fear_field=true", f"hydra.run.dir={tmp_path}/r",
                  cwd=tmp_path)
    assert out.returncode == 2
    assert "agent.variants.q: fear_field needs shield" in out.stderr


def test_the_installed_ffrepro_command_finds_the_configs(tmp_path):
    """The console script calls ``main`` from outside ``python -m`` (Hydra then looks for the
    configs differently)."""
    script = "import sys; from ffrepro.__main__ import main; sys.argv[1:] = ['--cfg', 'job'];main()"
    out = subprocess.run(
        [sys.executable, "-c", script], cwd=tmp_path, capture_output=True, text=True, timeout=120
    )
    assert out.returncode == 0, out.stderr
    assert "tests: 50" in out.stdout


@pytest.mark.slow
def test_map_stage_draws_a_generated_map(tmp_path):
    out = run_cli("stage=map", "env=generated", "env.generator.size=14", "env.generator.seed=5",
                  f"paths.store={tmp_path}/store", f"hydra.run.dir={tmp_path}/run", cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    rows = [line for line in out.stdout.splitlines() if line and set(line) <= set("SFHG")]
    assert len(rows) == 14 and rows[0].startswith("S") and rows[-1].endswith("G")
    assert "14 x 14 lake" in out.stdout and (tmp_path / "run" / "map.png").exists()
    assert list((tmp_path / "store" / "map").glob("*.npz"))  # cached for the jobs that follow


@pytest.mark.parametrize(
    "override, message",
    [
        ("exploration.checked_by=maybe", "exploration.checked_by='maybe': allowed are shield_and_"),
        ("fear_field.reset_on_retrain=1", "fear_field.reset_on_retrain=1: must be true or false"),
        ("curriculum.runtime_epsilon=1.5", "curriculum.runtime_epsilon=1.5: must be a number in"),
        ("fear_field.width_rule=max", "fear_field.width_rule='max': allowed are window_max, "
                                      "last_mismatch, current"),
        ("exploration.buffer=test", "exploration.buffer='test': allowed are episode, runtime"),
        ("shield.check=cells", "shield.check='cells': allowed are path, next_state"),
        ("model.retrain_rule=steps",
         "model.retrain_rule='steps': allowed are since_mismatch, timer"),
        ("model.keep_cut_short=yes", "model.keep_cut_short='yes': must be true or false"),
        ("qlearning.shared_updates=mean",
         "qlearning.shared_updates='mean': allowed are summed, averaged"),
        ("metrics.claims.h4_rivals=[q,adaptive]", "metrics.claims.h4_rivals=['q', 'adaptive']: "
                                                  "must be a list of variant names, each once"),
        ("metrics.claims.h4_rivals=[q,q]", "metrics.claims.h4_rivals=['q', 'q']: must be"),
        ("metrics.claims.h4_rivals=[]", "metrics.claims.h4_rivals=[]: must be"),
        ("metrics.claims.h4_rivals=q", "metrics.claims.h4_rivals='q': must be"),
    ],
)
def test_invalid_switch_values_name_the_key(make_cfg, override, message):
    with pytest.raises(ConfigError, match=re.escape(message)):
        validate(make_cfg(override, "paths.store=/nonexistent"))


def test_a_job_loads_neither_torch_nor_matplotlib_before_it_draws():
    """What every job imports (the app, the pipeline and its stages up to metrics, the sweep's
    callback): no torch (the model trains in compiled code), no matplotlib or seaborn (only the
    figures stage and the report draw)."""
    code = (
        "import sys, ffrepro.__main__, ffrepro.pipeline, ffrepro.sweep, ffrepro.stages.pretrain, "
        "ffrepro.stages.runtime, ffrepro.stages.metrics; "
        "print(sorted(m for m in ('torch', 'matplotlib', 'seaborn') if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"
