"""Stage ``pretrain`` (§8.1): pretrain every test, or load the result from the cache."""

from __future__ import annotations

from ffrepro.agents.pretraining import Pretrained, PretrainSettings, pretrain
from ffrepro.job import Job


def run(job: Job, settings: PretrainSettings | None = None) -> tuple[Pretrained, bool]:
    """The pretrained tables of ``job`` (or of other ``settings`` on the same lake); the flag
    says whether they came from the cache."""
    settings = settings or job.pretrain_settings()
    key = job.pretrain_key(settings)
    with job.store.locked("pretrain", key):
        stored = job.store.load("pretrain", key)
        if stored is not None:
            return Pretrained.from_arrays(stored), True
        result = pretrain(
            job.world, settings, job.params, job.cfg.model, job.test_seeds, quiet=job.quiet
        )
        job.store.save("pretrain", key, result.to_arrays(), {"settings": settings.__dict__})
        return result, False
