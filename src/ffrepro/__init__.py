"""ffrepro: a reproduction of the Fear Field framework for shielded RL in time-varying worlds."""

import hashlib
import os
from pathlib import Path

from gymnasium.envs.registration import register, registry

__version__ = "0.1.0"

ENV_ID = "ffrepro/TimeVariantFrozenLake-v0"


def _numba_cache_dir() -> str:
    """Numba's on-disk cache, one folder per version of the source.

    Numba checks only a cached function's own file, not the functions it calls in other modules,
    so an edit to a rule would leave stale machine code behind; keying the folder on a hash of
    every source file makes any edit start a fresh cache.
    """
    digest = hashlib.sha256()
    for path in sorted(Path(__file__).parent.rglob("*.py")):
        digest.update(path.read_bytes())
    root = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "ffrepro" / "numba"
    return str(root / digest.hexdigest()[:16])


os.environ.setdefault("NUMBA_CACHE_DIR", _numba_cache_dir())

if ENV_ID not in registry:
    register(id=ENV_ID, entry_point="ffrepro.envs.gym_env:TimeVariantFrozenLakeEnv")
