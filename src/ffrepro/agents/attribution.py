"""Where an unsafe state comes from: the source of its proposal and what let it through (issue 10).

=================  ==========================================================================
source             the proposal of the step that reached the hole
=================  ==========================================================================
``greedy``         the Q-table's choice (ties broken at random)
``exploration``    a random action: ``curriculum.runtime_epsilon`` or adaptive exploration's
                   ``epsilon_adapt`` (method §6, §9)
=================  ==========================================================================

=================  ==========================================================================
guard              what let the executed action through
=================  ==========================================================================
``unshielded``     nothing checked it: the variant has no shield, or the proposal was an
                   exploration executed unchecked (``exploration.checked_by=none``)
``model_error``    the shield (and the Fear Field, when on and checking the proposal) allowed it:
                   the model's prediction was wrong
``fallback``       every action was blocked, and the fallback chain (method §4) executed one the
                   checks block: the Fear Field condition dropped, or no shield-safe action left
=================  ==========================================================================

The source is the proposal's even when the shield replaced it: a blocked exploration whose
substitute fell in counts as ``exploration``. A hole ends its episode, so an episode has at most
one unsafe state; the loops record its cause per episode as ``1 + 3 * source + guard``
(:data:`NO_CAUSE` = 0 when the episode did not end in a hole).
"""

from __future__ import annotations

import numba as nb
import numpy as np

SOURCES = ("greedy", "exploration")
GUARDS = ("unshielded", "model_error", "fallback")
GREEDY, EXPLORATION = 0, 1
UNSHIELDED, MODEL_ERROR, FALLBACK = 0, 1, 2
NO_CAUSE = 0
#: ``unsafe_<source>_<guard>`` names, in the order of their codes 1..6.
COUNT_NAMES = tuple(f"unsafe_{s}_{g}" for s in SOURCES for g in GUARDS)


@nb.njit(cache=True, inline="always")
def unsafe_cause(explored, checked, allowed):
    """The code of an unsafe state whose proposal was random (``explored``) or greedy, whose
    executed action the shield ``checked`` (or not), and which the checks ``allowed`` (or the
    fallback chain chose)."""
    guard = (MODEL_ERROR if allowed else FALLBACK) if checked else UNSHIELDED
    return 1 + 3 * explored + guard


def decode(cause: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(source, guard)`` indices into :data:`SOURCES` and :data:`GUARDS` of cause codes 1..6;
    any other code (:data:`NO_CAUSE` on an unsafe state: a loop that did not record it) raises."""
    code = np.asarray(cause, np.int64) - 1
    if code.size and not (0 <= code.min() and code.max() < len(COUNT_NAMES)):
        wrong = sorted(set((code + 1).tolist()) - set(range(1, len(COUNT_NAMES) + 1)))
        raise ValueError(f"unsafe states with cause codes outside 1..{len(COUNT_NAMES)}: {wrong}")
    return code // 3, code % 3
