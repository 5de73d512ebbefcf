"""ffrepro: a reproduction of the Fear Field framework for shielded RL in time-varying worlds."""

from gymnasium.envs.registration import register, registry

__version__ = "0.1.0"

ENV_ID = "ffrepro/TimeVariantFrozenLake-v0"

if ENV_ID not in registry:
    register(id=ENV_ID, entry_point="ffrepro.envs.gym_env:TimeVariantFrozenLakeEnv")
