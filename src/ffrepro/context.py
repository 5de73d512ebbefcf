"""One job of a sweep: the composed config turned into the objects the stages wire together."""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np
from omegaconf import DictConfig, ListConfig, OmegaConf

import ffrepro
from ffrepro.agents.variants import Variant, variants_from_config
from ffrepro.drivers.pretraining import PretrainSettings
from ffrepro.envs.lake import Rewards
from ffrepro.envs.schedule import Schedule
from ffrepro.envs.world import World, build_world
from ffrepro.kernels.agent import Params
from ffrepro.lake_map import lake_map
from ffrepro.store import Store, key_of

# The cache keys (method §8): each is a hash of the whole resolved job config, the map and the code
# version, minus the keys below, so a new key enters both keys without an edit here. Each entry is
# a dotted key or a section (all its keys, the new ones too); tests/test_keys.py checks that every
# key conf/ declares is decided: in one of these lists or in PRETRAINING.

#: Keys that cannot change what a job stores (what to run, where, what to log and report, how to
#: judge it afterwards, the study's labels): in neither key.
NOT_RESULTS = ("stage", "paths", "store", "report", "tracking", "metrics", "study", "calibration",
               "hydra")  # fmt: skip

#: Keys only the runtime (§8.2) reads: in the runtime key, not the pretraining's, so a sweep over
#: them pretrains once. A new runtime-only key is declared by adding it here.
RUNTIME_ONLY = (
    "agent", "schedule", "fear_field", "exploration", "env.slip_prob",
    "shield.feedback_fear_field", "curriculum.runtime_epsilon",
    "model.n_dataset", "model.buffer_size", "model.retrain_rule",
)  # fmt: skip

#: Keys the pretraining (§8.1) reads: in both keys. (The keys need no such list, they take all but
#: the two above; it is the decision tests/test_keys.py asks of each new key.)
PRETRAINING = (
    "seed", "tests", "env.map", "env.max_episode_steps", "env.rewards", "env.generator",
    "curriculum.enabled", "curriculum.n_e", "curriculum.tasks", "curriculum.episodes_after",
    "curriculum.episodes", "curriculum.epsilon", "curriculum.epsilon_decay",
    "curriculum.dense_reward", "curriculum.dense_scale",
    "qlearning.alpha", "qlearning.gamma", "qlearning.q_init", "qlearning.shield_aware_bootstrap",
    "qlearning.num_envs", "qlearning.shared_updates", "shield.feedback_shield", "shield.check",
    "model.hidden", "model.learning_rate", "model.batch_size", "model.epochs",
    "model.given_model_samples", "model.keep_cut_short",
)  # fmt: skip


def covered(key: str, sections: tuple[str, ...]) -> bool:
    """``key`` (dotted) is one of ``sections`` or inside one."""
    return any(key == s or key.startswith(s + ".") for s in sections)


def config_leaves(cfg: DictConfig, leave_out: tuple[str, ...]) -> dict:
    """Every leaf of ``cfg`` (dotted key: resolved value; a list is a leaf) outside
    ``leave_out``. Left-out keys are never resolved (``paths`` needs Hydra's runtime)."""
    leaves = {}

    def walk(node, prefix):
        for key, value in node.items_ex(resolve=False):
            name = f"{prefix}{key}"
            if covered(name, leave_out):
                continue
            if isinstance(value, DictConfig):
                walk(value, f"{name}.")
            else:
                value = node[key]  # resolved
                leaves[name] = OmegaConf.to_container(value, resolve=True) \
                    if isinstance(value, ListConfig) else value

    walk(cfg, "")
    return leaves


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
        """The pretraining's key: the config but :data:`NOT_RESULTS` and :data:`RUNTIME_ONLY`
        (with ``settings``' dense reward: Fig. 8's extra forms), the map, the code version."""
        config = config_leaves(self.cfg, NOT_RESULTS + RUNTIME_ONLY)
        config["curriculum.dense_reward"] = settings.dense_reward
        return key_of({"config": config, "settings": settings.__dict__, "map": self.desc,
                       "code": ffrepro.source_hash()})

    def runtime_key(self) -> str:
        """The runtime results' key: the pretraining's and the config but :data:`NOT_RESULTS`."""
        return key_of({"pretrain": self.pretrain_key(self.pretrain_settings()),
                       "config": config_leaves(self.cfg, NOT_RESULTS)})
