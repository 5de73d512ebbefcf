"""Cause codes of unsafe states: ``1 + 3 * source + guard``, decoded back; no code 0 on a hole."""

import numpy as np
import pytest

from ffrepro.agents.attribution import COUNT_NAMES, decode, unsafe_cause


def test_every_cause_decodes_to_its_source_and_guard():
    """Exploration (1) let through by a model error (1): 1 + 3 + 1 = 5, the fifth count name."""
    assert unsafe_cause(1, True, True) == 5 and COUNT_NAMES[4] == "unsafe_exploration_model_error"
    codes = [unsafe_cause(e, c, a) for e in (0, 1) for c in (False, True) for a in (False, True)]
    source, guard = decode(np.array(codes))
    assert source.tolist() == [0, 0, 0, 0, 1, 1, 1, 1]
    assert guard.tolist() == [0, 0, 2, 1, 0, 0, 2, 1]  # unchecked: unshielded, allowed or not


@pytest.mark.parametrize("bad", [0, 7, -1])
def test_an_unsafe_state_without_a_recorded_cause_is_an_error(bad):
    with pytest.raises(ValueError, match="cause codes outside 1..6"):
        decode(np.array([1, bad]))
    assert [a.tolist() for a in decode(np.array([], np.int8))] == [[], []]
