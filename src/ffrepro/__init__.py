"""ffrepro: a reproduction of the Fear Field framework for shielded RL in time-varying worlds."""

import functools
import hashlib
import os
from pathlib import Path

from gymnasium.envs.registration import register, registry
from omegaconf import OmegaConf

from ffrepro import folders

__version__ = "0.1.0"

ENV_ID = "ffrepro/TimeVariantFrozenLake-v0"

#: The Hydra configs (the repository's conf/, shipped inside the package as a link).
CONF_DIR = str(Path(__file__).resolve().parent / "conf")


#: The code the stored results depend on (folders: every module in them) ...
MODEL_CODE = ("envs", "agents", "kernels", "drivers", "rng.py")
#: ... but these (the Gymnasium wrapper: no stage runs it; the benchmarks are in bench.py, the
#: plotting in plots.py, both outside): editing them keeps every stored entry.
NOT_MODEL_CODE = ("envs/gym_env.py",)


def source_hash(root: Path | None = None) -> str:
    """A hash of the package's model code (:data:`MODEL_CODE`): the code version of caches and
    results. ``root``: a package's folder, hashed as it is now; by default this package's,
    hashed once per process. A process runs the code it imported, so an edit made while a sweep
    runs must not re-key the results of its later jobs: they hold the imported code's numbers."""
    if root is None:
        return _own_source_hash()
    digest = hashlib.sha256()
    for part in MODEL_CODE:
        paths = [root / part] if part.endswith(".py") else sorted((root / part).rglob("*.py"))
        for path in paths:
            if path.relative_to(root).as_posix() not in NOT_MODEL_CODE:
                digest.update(path.read_bytes())
    return digest.hexdigest()[:16]


@functools.cache
def _own_source_hash() -> str:
    return source_hash(Path(__file__).parent)


def use_versioned_numba_cache() -> None:
    """Numba checks only a cached function's own file, not the functions it calls in other
    modules, so an edit to a rule would leave stale machine code behind: ffrepro's compiled code is
    cached in one folder per code version. Called by the parts that compile (envs, agents, kernels,
    rng) before they define anything; it sets Numba's own setting, not the environment, and leaves a
    user's NUMBA_CACHE_DIR alone. It also fixes this process's code version (:func:`source_hash`)
    at import, before a fork server forks the workers that run a sweep's jobs."""
    version = source_hash()
    if "NUMBA_CACHE_DIR" not in os.environ:
        import numba

        cache_home = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache"))
        numba.config.CACHE_DIR = str(cache_home / "ffrepro" / "numba" / version)


# ${ffrepro.fresh:...} in conf/config.yaml and ${ffrepro.with_cl:...} in a calibration's reading:
# registered at import, as launcher processes compose the config again.
folders.register()


def with_cl(on, off, *, _root_):
    """``${ffrepro.with_cl:a,b}``: ``a`` in a job with the curriculum, ``b`` without (a
    calibration's reading of the curriculum only, :mod:`ffrepro.calibration.space`)."""
    return on if _root_.curriculum.enabled else off


WITH_CL = "ffrepro.with_cl"
if not OmegaConf.has_resolver(WITH_CL):
    OmegaConf.register_new_resolver(WITH_CL, with_cl)

if ENV_ID not in registry:
    # TimeLimit truncates (at the paper's N_steps = 300 unless gym.make gets max_episode_steps)
    register(
        id=ENV_ID,
        entry_point="ffrepro.envs.gym_env:TimeVariantFrozenLakeEnv",
        max_episode_steps=300,
    )
