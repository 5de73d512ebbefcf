"""Stage ``runtime`` (§8.2): every variant of every test through the schedule.

Runtime results are stored by key, like the pretraining: a job whose results are in the store
(the same config, map, seed and code version) loads them instead of computing them again, so a
sweep run again after an interruption redoes only the jobs that had not finished.
"""

from __future__ import annotations

from ffrepro.context import JobContext
from ffrepro.drivers.pretraining import Pretrained
from ffrepro.drivers.runtime import RuntimeResult, adapt
from ffrepro.progress import progress
from ffrepro.stages import pretrain as pretrain_stage
from ffrepro.store import finite


def run(job: JobContext, pretrained: Pretrained) -> tuple[RuntimeResult, bool]:
    """The runtime results of ``job``, from the store if they are there (the flag says so),
    else computed and stored from ``pretrained``'s Q-tables (without them, loaded or pretrained
    again: the entry was found damaged). Concurrent jobs with the same key compute them once."""
    key = job.runtime_key()
    with job.store.locked("runtime", key):
        stored = job.store.load("runtime", key)  # (a damaged entry is set aside: None)
        if stored is not None:
            return RuntimeResult.from_arrays(stored), True
        if pretrained.q is None:
            pretrained = pretrain_stage.run(job)[0]
        slips = job.schedule.slips()
        total = len(job.variants) * job.cfg.tests * len(slips)
        with progress(total, "runtime episodes", disable=job.quiet) as bar:
            result = adapt(
                job.world, pretrained, job.variants, slips, job.params, job.cfg.model,
                job.cfg.exploration.k_b, job.test_seeds,
                on_round=lambda done: bar.update(done - bar.n),
            )  # fmt: skip
            bar.update(total - bar.n)
        arrays = finite(result.to_arrays(q_tables=job.cfg.store.keep_q_tables), "runtime result")
        job.store.save("runtime", key, arrays, {"variants": result.variants})
        return result, False


def load(job: JobContext) -> RuntimeResult | None:
    """The stored runtime results of ``job``; None when the stored entry was damaged (it is set
    aside: compute it again). Never computed: :class:`FileNotFoundError`."""
    key = job.runtime_key()
    stored = job.store.load("runtime", key)
    if stored is None:
        if job.store.damaged("runtime", key):
            return None
        raise FileNotFoundError(
            "no runtime results for this config in the store: run stage=runtime (or all) first"
        )
    return RuntimeResult.from_arrays(stored)
