"""Stage ``pretrain`` (§8.1): pretrain every test, or load the result from the cache."""

from __future__ import annotations

from ffrepro.context import JobContext
from ffrepro.drivers.pretraining import Pretrained, PretrainSettings, pretrain
from ffrepro.progress import progress
from ffrepro.store import finite


def load(job: JobContext, settings: PretrainSettings | None = None) -> Pretrained | None:
    """The stored pretraining of ``job`` (or of other ``settings``), or None."""
    stored = job.store.load("pretrain", job.pretrain_key(settings or job.pretrain_settings()))
    return None if stored is None else Pretrained.from_arrays(stored)


def damaged(job: JobContext, settings: PretrainSettings | None = None) -> bool:
    """The stored pretraining was damaged and set aside (compute it again: same code version)."""
    return job.store.damaged("pretrain", job.pretrain_key(settings or job.pretrain_settings()))


def run(
    job: JobContext, settings: PretrainSettings | None = None, q_table: bool = True
) -> tuple[Pretrained, bool]:
    """The pretrained tables of ``job`` (or of other ``settings`` on the same lake); the flag
    says whether they came from the cache. Without ``q_table`` (Fig. 8's extra forms: only
    their visits and greedy success are read) the Q-tables are neither needed nor stored."""
    settings = settings or job.pretrain_settings()
    key = job.pretrain_key(settings)
    with job.store.locked("pretrain", key):
        stored = load(job, settings)
        if stored is not None and (stored.q is not None or not q_table):
            return stored, True
        total = len(job.test_seeds) * settings.episodes
        with progress(total, "pretrain episodes", disable=job.quiet) as bar:
            result = pretrain(
                job.world, settings, job.params, job.cfg.model, job.test_seeds,
                on_chunk=lambda done: bar.update(done - bar.n),
            )  # fmt: skip
            bar.update(total - bar.n)
        arrays = finite(result.to_arrays(q_table), "pretraining")
        job.store.save("pretrain", key, arrays, {"settings": settings.__dict__})
        return result, False
