"""Stage ``pretrain`` (§8.1): pretrain every test, or load the result from the cache.

The Q-tables are stored apart from the rest (:data:`ffrepro.store.Q_TABLES`): only a later
runtime, or Fig. 9's trace, reads them, so a job whose runtime results (and trace) are stored loads
the rest alone, and a sweep's end may remove them (``store.keep_pretraining_q_tables``). A job that
needs them when they are gone pretrains again, to the same numbers.
"""

from __future__ import annotations

import dataclasses

from ffrepro.context import JobContext
from ffrepro.drivers.pretraining import Pretrained, PretrainSettings, pretrain
from ffrepro.progress import progress
from ffrepro.store import PRETRAIN, Q_TABLES, finite


def load(
    job: JobContext, settings: PretrainSettings | None = None, q_table: bool = False
) -> Pretrained | None:
    """The stored pretraining of ``job`` (or of other ``settings``), with its Q-tables if
    ``q_table`` (else as stored: with them only in an entry written before they had their own),
    or None when it (or those Q-tables) is not stored."""
    key = job.pretrain_key(settings or job.pretrain_settings())
    stored = job.store.load(PRETRAIN, key)
    if stored is None:
        return None
    pretrained = Pretrained.from_arrays(stored)
    if not q_table or pretrained.q is not None:
        return pretrained
    q = job.store.load(Q_TABLES, key)
    return None if q is None else dataclasses.replace(pretrained, q=q["q"])


def damaged(job: JobContext, settings: PretrainSettings | None = None) -> bool:
    """The stored pretraining or its Q-tables were damaged and set aside (compute them again:
    same code version)."""
    key = job.pretrain_key(settings or job.pretrain_settings())
    return job.store.damaged(PRETRAIN, key) or job.store.damaged(Q_TABLES, key)


def run(
    job: JobContext, settings: PretrainSettings | None = None, q_table: bool = True
) -> tuple[Pretrained, bool]:
    """The pretrained tables of ``job`` (or of other ``settings`` on the same lake); the flag
    says whether they came from the cache. With ``q_table`` (the job reads them: its runtime or
    Fig. 9's trace is not stored) the Q-tables too, pretrained again if the store has the rest
    alone; computed, they are stored only then."""
    settings = settings or job.pretrain_settings()
    key = job.pretrain_key(settings)
    with job.store.locked(PRETRAIN, key):
        stored = load(job, settings, q_table)
        if stored is not None:
            return stored, True
        if q_table and job.store.path(PRETRAIN, key).exists():
            print(f"ffrepro: pretraining {key} again: its Q-tables are not in the store (a "
                  "sweep's end removes them: store.keep_pretraining_q_tables); the same numbers",
                  flush=True)  # fmt: skip
        total = len(job.test_seeds) * settings.episodes
        with progress(total, "pretrain episodes", disable=job.quiet) as bar:
            result = pretrain(
                job.world, settings, job.params, job.cfg.model, job.test_seeds,
                on_chunk=lambda done: bar.update(done - bar.n),
            )  # fmt: skip
            bar.update(total - bar.n)
        arrays = finite(result.to_arrays(), "pretraining")
        if q_table:
            job.store.save(Q_TABLES, key, {"q": arrays.pop("q")}, {"settings": settings.__dict__})
        arrays.pop("q", None)
        if not job.store.path(PRETRAIN, key).exists():  # (the same arrays: kept as they are)
            job.store.save(PRETRAIN, key, arrays, {"settings": settings.__dict__})
        return result, False
