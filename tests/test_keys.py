"""The cache keys cannot go stale (issue 22): each is built from the whole job config minus
documented lists (ffrepro.context), every key conf/ declares is decided, the study's factors
change the keys they should, and the code version reads only the code the results depend on."""

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

import ffrepro
from ffrepro.config import declared_keys
from ffrepro.context import NOT_RESULTS, PRETRAINING, RUNTIME_ONLY, covered
from ffrepro.robustness.grid import factors

CONF = Path(__file__).resolve().parents[1] / "conf"
DECIDED = NOT_RESULTS + RUNTIME_ONLY + PRETRAINING


def undecided(keys) -> list[str]:
    """The keys in none of the lists (a section is decided when the lists decide inside it)."""
    return sorted(k for k in keys if not covered(k, DECIDED)
                  and not any(d.startswith(k + ".") for d in DECIDED))  # fmt: skip


def test_an_undecided_key_is_found():
    assert undecided({"model", "model.hidden", "model.new_rule", "fear_field.width_rule",
                      "shield", "newsection.x"}) == ["model.new_rule", "newsection.x"]


def test_every_key_conf_declares_is_decided():
    """A key added to conf/ must be put in ffrepro.context's NOT_RESULTS, RUNTIME_ONLY or
    PRETRAINING (it enters the keys anyway: the lists decide which, and what to leave out)."""
    declared = {k for k in declared_keys() if not k.endswith(".defaults")}  # (Hydra's lists)
    assert undecided(declared) == []


def test_the_lists_do_not_overlap():
    for key in DECIDED:
        owners = [name for name, keys in (("NOT_RESULTS", NOT_RESULTS),
                  ("RUNTIME_ONLY", RUNTIME_ONLY), ("PRETRAINING", PRETRAINING))
                  if covered(key, keys)]  # fmt: skip
        assert len(owners) == 1, (key, owners)


def keys(job):
    return job.pretrain_key(job.pretrain_settings()), job.runtime_key()


@pytest.mark.parametrize("group", sorted(p.name for p in CONF.iterdir() if p.is_dir()
                                         and p.name not in ("hydra", "experiment")))  # fmt: skip
def test_every_option_of_every_group_composes_into_keys(job_of, group):
    """Keys of every option (left-out keys such as paths are never resolved)."""
    seen = set()
    for option in sorted((CONF / group).glob("*.yaml")):
        extra = ["env.generator.size=12"] if option.stem == "generated" else []
        seen.add(keys(job_of(f"{group}={option.stem}", *extra))[1])
    assert len(seen) == len(list((CONF / group).glob("*.yaml")))  # each option is its own


def test_a_new_key_enters_both_keys_and_a_runtime_only_one_only_the_runtimes(job_of):
    base = keys(job_of())
    pre, run = keys(job_of("+qlearning.new_setting=1"))
    assert pre != base[0] and run != base[1]
    pre, run = keys(job_of("+fear_field.new_setting=1"))
    assert pre == base[0] and run != base[1]
    assert keys(job_of("report.fig9_episodes_per_period=0", "tracking.episodes_per_point=5",
                       "metrics.convergence_window=3", "stage=runtime")) == base  # fmt: skip


STUDY = ["experiment=robustness", "env.generator.size=12", "env.generator.seed=1"]


def study_factors(make_cfg):
    return factors(make_cfg(*STUDY).study)


@pytest.mark.slow
def test_every_factor_of_the_study_changes_the_key(job_of, make_cfg):
    """Each level but the default gives other runtime results; a runtime-side factor the same
    pretraining; one that reruns nothing (convergence_window) the same keys."""
    default = keys(job_of(*STUDY))
    checked = 0
    for factor in study_factors(make_cfg):
        for level in factor.levels[1:]:
            pre, run = keys(job_of(*STUDY, *factor.overrides(level)))
            if not factor.rerun:
                assert (pre, run) == default, factor.name
                continue
            assert run != default[1], (factor.name, level)
            runtime_side = factor.key is None or covered(factor.key, RUNTIME_ONLY)
            assert (pre == default[0]) == runtime_side, (factor.name, level)
            checked += 1
    assert checked >= 10


def test_the_code_version_leaves_out_benchmarks_wrapper_and_plots(tmp_path):
    package = Path(ffrepro.__file__).parent
    copy = tmp_path / "ffrepro"
    shutil.copytree(package, copy, symlinks=True, ignore=shutil.ignore_patterns("__pycache__"))
    assert ffrepro.source_hash(copy) == ffrepro.source_hash()
    for name in ("bench.py", "envs/gym_env.py", "plots.py", "tables.py"):
        with open(copy / name, "a") as handle:
            handle.write("\n# an edit\n")
    assert ffrepro.source_hash(copy) == ffrepro.source_hash()
    with open(copy / "agents/fear_field.py", "a") as handle:
        handle.write("\n# an edit\n")
    assert ffrepro.source_hash(copy) != ffrepro.source_hash()


def test_an_edit_while_a_process_runs_does_not_change_its_code_version(tmp_path):
    """A process runs the code it imported: a sweep's later jobs key their results by it, not by
    an edit made meanwhile (a store entry keyed by the edited code would hold the old code's
    numbers). The version is fixed when the compiled code is imported, as a fork server does
    before its workers' first jobs, whatever NUMBA_CACHE_DIR says. A package named explicitly is
    hashed as it is now."""
    copy = tmp_path / "ffrepro"
    shutil.copytree(Path(ffrepro.__file__).parent, copy, symlinks=True,
                    ignore=shutil.ignore_patterns("__pycache__"))  # fmt: skip
    probe = (
        "import ffrepro, pathlib; root = pathlib.Path(ffrepro.__file__).parent; "
        "before = ffrepro.source_hash(root); import ffrepro.kernels; "
        "open(root / 'agents/fear_field.py', 'a').write('#'); "
        "print(ffrepro.__file__, ffrepro.source_hash() == before, "
        "ffrepro.source_hash(root) == before)"
    )
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env |= {"PYTHONPATH": str(tmp_path), "NUMBA_CACHE_DIR": str(tmp_path / "numba")}
    out = subprocess.run([sys.executable, "-c", probe], env=env, capture_output=True, text=True,
                         check=True)  # fmt: skip
    assert out.stdout.split() == [str(copy / "__init__.py"), "True", "False"]
