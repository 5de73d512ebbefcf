"""One job of a sweep: the composed config turned into the objects the stages wire together."""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np
from omegaconf import DictConfig, OmegaConf

import ffrepro
from ffrepro.agents.variants import Variant, variants_from_config
from ffrepro.drivers.pretraining import PretrainSettings
from ffrepro.envs.lake import Rewards
from ffrepro.envs.schedule import Schedule
from ffrepro.envs.world import World, build_world
from ffrepro.kernels.agent import Params
from ffrepro.lake_map import lake_map
from ffrepro.store import Store, key_of

#: The model's settings only retraining (at runtime) reads: a sweep over them pretrains once.
RUNTIME_MODEL_KEYS = ("n_dataset", "buffer_size", "retrain_rule")


@dataclass
class JobContext:
    """What the stages of one job share, built from its config when first asked for: the lake
    (``world``), the loops' ``params``, the ``schedule``, the ``variants``, the tests' seeds, the
    result store and its keys. It runs nothing: the stages do."""

    cfg: DictConfig
    out_dir: Path
    quiet: bool = False

    @cached_property
    def desc(self) -> list[str]:
        return lake_map(self.cfg)

    @cached_property
    def world(self) -> World:
        return build_world(self.desc, Rewards(**self.cfg.env.rewards))

    @cached_property
    def params(self) -> Params:
        return Params.from_config(self.cfg)

    @cached_property
    def schedule(self) -> Schedule:
        return Schedule(self.cfg.schedule.periods)

    @cached_property
    def variants(self) -> list[Variant]:
        return variants_from_config(self.cfg.agent.variants)

    @cached_property
    def test_seeds(self) -> list[np.random.SeedSequence]:
        """Test ``i``'s seed depends only on the master seed and ``i`` (not on ``tests``)."""
        return [
            np.random.SeedSequence(self.cfg.seed, spawn_key=(i,)) for i in range(self.cfg.tests)
        ]

    @cached_property
    def store(self) -> Store:
        return Store(self.cfg.paths.store)

    def pretrain_settings(self, dense_reward: str | None = None) -> PretrainSettings:
        settings = PretrainSettings.from_config(
            self.cfg.curriculum, self.cfg.model, self.cfg.qlearning
        )
        if dense_reward is not None:
            settings = PretrainSettings(**{**settings.__dict__, "dense_reward": dense_reward})
        return settings

    def pretrain_key(self, settings: PretrainSettings) -> str:
        """Everything that determines a pretraining (method §8), and the code version."""
        c = self.cfg
        q = OmegaConf.to_container(c.qlearning)
        q.pop("runtime_epsilon", None)  # runtime only: a sweep over it pretrains once
        model = {k: v for k, v in c.model.items() if k not in RUNTIME_MODEL_KEYS}
        return key_of({
            "map": self.desc, "rewards": dict(c.env.rewards), "steps": c.env.max_episode_steps,
            "settings": settings.__dict__, "q": q,
            "feedback": c.shield.feedback_shield, "check": c.shield.check, "model": model,
            "seed": c.seed, "tests": c.tests, "code": ffrepro.source_hash(),
        })  # fmt: skip

    def runtime_key(self) -> str:
        c = self.cfg
        return key_of({
            "pretrain": self.pretrain_key(self.pretrain_settings()),
            "variants": OmegaConf.to_container(c.agent.variants),
            "schedule": self.schedule.periods, "slip_prob": c.env.slip_prob,
            "shield": OmegaConf.to_container(c.shield),
            "fear_field": OmegaConf.to_container(c.fear_field),
            "exploration": OmegaConf.to_container(c.exploration),
            "runtime_epsilon": c.qlearning.runtime_epsilon,
            "model": {k: c.model[k] for k in RUNTIME_MODEL_KEYS},
        })  # fmt: skip
