"""Stage ``figures``: this job's pictures (pretraining heat map, reward per episode)."""

from __future__ import annotations

from pathlib import Path

from ffrepro import plots
from ffrepro.agents.pretraining import Pretrained
from ffrepro.agents.variants import LABELS
from ffrepro.job import Job


def run(job: Job, pretrained: Pretrained, metrics: dict) -> list[Path]:
    curriculum = "with CL" if job.cfg.curriculum.enabled else "without CL"
    heat = plots.heatmaps(
        [(f"{curriculum} ({job.cfg.curriculum.dense_reward} dense reward); greedy success "
          f"{pretrained.greedy_success:.0%}",
          plots.visit_heatmap(pretrained.visits.sum(axis=0), job.world.holes))],
        job.out_dir / "pretrain_heatmap.png", "Visits during pretraining (Fig. 8)",
    )  # fmt: skip
    panels = [
        (LABELS.get(name, name), [(curriculum, curves, "-")])
        for name, curves in metrics["curves"].items()
    ]
    rewards = plots.reward_curves(
        panels,
        job.schedule.periods,
        job.out_dir / "reward.png",
        f"Runtime adaptation, {curriculum} pretraining (Fig. 10)",
    )
    return [heat, rewards]
