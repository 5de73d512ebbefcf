"""Stage ``pretrain``: the Q-tables stored apart, loaded only when a job reads them, pretrained
again (to the same numbers) when they are gone; entries written before (Q-tables inside) read."""

import numpy as np
import pytest

from ffrepro.context import JobContext
from ffrepro.stages import pretrain as pretrain_stage
from ffrepro.stages import runtime as runtime_stage
from ffrepro.store import PRETRAIN, Q_TABLES, read_npz

SMALL = ["experiment=smoke", "agent=shielded", "tests=2", "curriculum=on"]


@pytest.fixture
def job(make_cfg, tmp_path):
    return JobContext(make_cfg(*SMALL, f"paths.store={tmp_path}"), tmp_path, quiet=True)


def no_pretraining(monkeypatch):
    monkeypatch.setattr(pretrain_stage, "pretrain", lambda *a, **k: pytest.fail("pretrained"))


def test_the_q_tables_are_stored_apart_and_pretrained_again_when_gone(job, monkeypatch, capsys):
    first, cached = pretrain_stage.run(job)
    key = job.pretrain_key(job.pretrain_settings())
    assert not cached and first.q.shape == (2, job.world.holes.size, 4)
    assert "q" not in read_npz(job.store.path(PRETRAIN, key))
    np.testing.assert_array_equal(read_npz(job.store.path(Q_TABLES, key))["q"], first.q)
    with monkeypatch.context() as patch:
        no_pretraining(patch)
        small, cached = pretrain_stage.run(job, q_table=False)
        assert cached and small.q is None
        np.testing.assert_array_equal(small.visits, first.visits)
        assert pretrain_stage.run(job)[1]  # with the Q-tables: from the store too
    entry = job.store.path(PRETRAIN, key).read_bytes()
    assert job.store.remove_q_tables(key) > 0 and not job.store.path(Q_TABLES, key).exists()
    with monkeypatch.context() as patch:
        no_pretraining(patch)
        assert pretrain_stage.run(job, q_table=False)[1]  # the rest is still there
    # a job that reads them pretrains again, says so in one line, to the same numbers
    capsys.readouterr()
    again, cached = pretrain_stage.run(job)
    said = [line for line in capsys.readouterr().out.splitlines() if "again" in line]
    assert not cached and len(said) == 1 and key in said[0]
    np.testing.assert_array_equal(again.q, first.q)
    np.testing.assert_array_equal(again.greedy_outcome, first.greedy_outcome)
    assert job.store.path(PRETRAIN, key).read_bytes() == entry  # kept as it was


def test_a_runtime_from_a_pretraining_without_q_tables_pretrains_again(job):
    first = runtime_stage.run(job, pretrain_stage.run(job)[0])[0]
    job.store.path("runtime", job.runtime_key()).unlink()
    job.store.remove_q_tables(job.pretrain_key(job.pretrain_settings()))
    small, _ = pretrain_stage.run(job, q_table=False)  # (the runtime was stored when planned)
    again, cached = runtime_stage.run(job, small)
    assert not cached
    for name in first.episodes._fields:
        np.testing.assert_array_equal(getattr(again.episodes, name),
                                      getattr(first.episodes, name))  # fmt: skip


def test_an_entry_written_before_with_its_q_tables_inside_reads(job, monkeypatch):
    first, _ = pretrain_stage.run(job)
    key = job.pretrain_key(job.pretrain_settings())
    job.store.remove_q_tables(key)
    job.store.save(PRETRAIN, key, first.to_arrays(), {})  # the format before: q inside
    with monkeypatch.context() as patch:
        no_pretraining(patch)
        old, cached = pretrain_stage.run(job)
        assert cached
        np.testing.assert_array_equal(old.q, first.q)
    # removing its Q-tables writes it again without them; the rest reads as it was
    assert job.store.remove_q_tables(key) > 0
    assert "q" not in read_npz(job.store.path(PRETRAIN, key))
    rest = pretrain_stage.load(job)
    assert rest.q is None and np.array_equal(rest.reward, first.reward)
