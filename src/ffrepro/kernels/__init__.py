"""Compiled per-lane loops (Numba).

They read tables built by the concept modules and call the rules of :mod:`ffrepro.envs` and
:mod:`ffrepro.agents`. A few rules are written only inside the loops of :mod:`.agent`, in line
with the loop's state: the model-mismatch check of the shield's model (an error along the action's
axis above ``lambda_bar``), which motions give a model sample (method §3), the retraining trigger
(``n_dataset`` samples since the first mismatch, or the timer: Algorithm 1, lines 6-8), the
feedback update of a blocked proposal (method §4) and pretraining's synchronous, summed or averaged
updates (method §2). Their readable twin is :mod:`ffrepro.reference` (``run_robot``,
``pretrain_lane``), which the tests hold the loops to, step by step.
"""

from ffrepro import use_versioned_numba_cache

use_versioned_numba_cache()  # before any compiled loop is defined
