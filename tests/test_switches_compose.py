"""Every switch of the paper's open readings, as a sweep would set it from the command line,
reaches what the job runs (issue 10): the loops' parameters, the pretraining settings, the
schedule and the cache keys (a runtime-only switch must not pretrain again); the metrics' own
switches: tests/stages/test_metrics_stage.py."""

import pytest

# override -> (what the job now holds, a test of it), and whether pretraining depends on it
SWEEP = {
    "qlearning.q_init=1.0": (lambda j: j.pretrain_settings().q_init, 1.0, True),
    "qlearning.shield_aware_bootstrap=false": (lambda j: j.params.shield_aware, False, True),
    "curriculum.n_e=50": (lambda j: (j.pretrain_settings().n_e, j.pretrain_settings().episodes),
                          (50, 50 * 200 + 1000), True),
    "qlearning.num_envs=2": (lambda j: j.pretrain_settings().num_envs, 2, True),
    "model.n_dataset=500": (lambda j: j.params.n_dataset, 500, False),  # retraining: runtime only
    "model.buffer_size=50": (lambda j: j.cfg.model.buffer_size, 50, False),
    "schedule.periods=[[0,5],[3,7]]": (lambda j: j.schedule.slips().tolist(), [0] * 5 + [3] * 7,
                                       False),
    "exploration.checked_by=none": (lambda j: j.params.explore_check, 2, False),
    "fear_field.reset_on_retrain=true": (lambda j: j.params.reset_on_retrain, True, False),
    "curriculum.runtime_epsilon=0.1": (lambda j: j.params.runtime_epsilon, 0.1, False),
    "fear_field.width_rule=current": (lambda j: j.params.width_rule, 2, False),
    "exploration.checked_by=shield": (lambda j: j.params.explore_check, 1, False),
    "exploration.buffer=runtime": (lambda j: j.params.runtime_buffer, True, False),
    # issue 20: the shield's check and the given model's data are pretraining's too
    "shield.check=next_state": (lambda j: j.params.path_check, False, True),
    "model.retrain_rule=timer": (lambda j: j.params.retrain_timer, True, False),
    "model.keep_cut_short=true": (lambda j: j.params.keep_cut_short, True, True),
    "qlearning.shared_updates=averaged": (lambda j: j.params.averaged_updates, True, True),
}  # fmt: skip


@pytest.mark.parametrize("override", list(SWEEP))
def test_a_swept_switch_reaches_the_job_and_its_cache_keys(job_of, override):
    default, job = job_of(), job_of(override)
    get, value, pretraining = SWEEP[override]
    assert get(job) == value and get(default) != value
    settings = default.pretrain_settings()
    same_pretraining = job.pretrain_key(job.pretrain_settings()) == default.pretrain_key(settings)
    assert same_pretraining is not pretraining
    assert job.runtime_key() != default.runtime_key()
