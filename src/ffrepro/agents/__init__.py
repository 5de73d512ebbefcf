"""The agent's rules, one module per concept of the paper (§3.3-§7), and where an unsafe state
comes from (:mod:`.attribution`)."""

from ffrepro import use_versioned_numba_cache

use_versioned_numba_cache()  # before any compiled rule is defined
