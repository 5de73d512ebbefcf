"""A job's memory, estimated from its config before it computes (issue 24): the arrays that grow
with its counts (method §10's per-episode records, one Q-table per test and variant, the model's
sample buffers, Fig. 9's trace), against the memory this machine has.

The estimate counts the bytes of those arrays (what the drivers allocate: ffrepro.drivers.runtime,
ffrepro.drivers.pretraining, ffrepro.kernels.agent.Episodes), twice for the runtime's records
(the metrics stage holds a second copy), plus the interpreter with its libraries loaded.
"""

from __future__ import annotations

import os
from pathlib import Path

from ffrepro.envs.schedule import FIG9_SLIPS

BASE = 600 * 2**20  # the interpreter and its libraries (a smoke job peaks at 535 MB)
EPISODE_RECORD = 74  # bytes a lane and episode (Episodes: 7 int64/float64, 2 int8, 2 widths)
STATE_RUNTIME = 46  # bytes a lane and state at runtime (Q 4 x 8, two masks, a stamp, visits)
STATE_PRETRAIN = 41  # bytes a test and state in pretraining (Q, shield mask, visits)
PRETRAIN_EPISODE = 25  # bytes a test and pretraining episode (reward, steps, outcome, epsilon)
SAMPLE = 6  # bytes a sample of a lane's FIFO (int8 u, int16 d, two each)
GIVEN_SAMPLE = 48  # bytes a sample the given model is fitted on (inputs, targets, weights)
TRACE_STEP = 7 * 8  # bytes a step of Fig. 9's trace


def pretrain_episodes(curriculum) -> int:
    if curriculum.enabled:
        return curriculum.n_e * curriculum.tasks + curriculum.episodes_after
    return curriculum.episodes


def job_bytes(cfg, n_states: int) -> int:
    """The estimate for ``cfg`` on a lake of ``n_states`` cells."""
    tests, variants = cfg.tests, len(cfg.agent.variants)
    episodes = sum(int(e) for _, e in cfg.schedule.periods)
    pretrain = tests * (STATE_PRETRAIN * n_states
                        + PRETRAIN_EPISODE * pretrain_episodes(cfg.curriculum)
                        + GIVEN_SAMPLE * cfg.model.given_model_samples)  # fmt: skip
    lanes = tests * variants
    runtime = lanes * (STATE_RUNTIME * n_states + SAMPLE * cfg.model.buffer_size
                       + 2 * EPISODE_RECORD * episodes)  # fmt: skip
    trace = 0
    if cfg.curriculum.enabled:  # (the curriculum-on job runs Fig. 9's trace, one lane)
        trace_episodes = len(FIG9_SLIPS) * cfg.report.fig9_episodes_per_period
        trace = TRACE_STEP * trace_episodes * cfg.env.max_episode_steps
    return BASE + pretrain + runtime + trace


def machine_bytes() -> int:
    """The memory this process may use: the machine's, or its cgroup's limit when lower."""
    total = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    try:
        limit = Path("/sys/fs/cgroup/memory.max").read_text().strip()
    except OSError:
        return total
    return min(total, int(limit)) if limit.isdigit() else total


def gib(n: int) -> str:
    return f"{n / 2**30:.1f} GiB"
