"""The time-variant Frozen Lake: dynamics, maps, schedule, geometry, the world, Gymnasium env."""

from ffrepro import use_versioned_numba_cache

use_versioned_numba_cache()  # before any compiled geometry is defined
