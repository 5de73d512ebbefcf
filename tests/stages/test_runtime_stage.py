"""Stage ``runtime``: results stored by key and loaded, not computed again (a rerun resumes)."""

import numpy as np
import pytest

from ffrepro.context import JobContext
from ffrepro.stages import pretrain as pretrain_stage
from ffrepro.stages import runtime as runtime_stage

SMALL = ["experiment=smoke", "agent=shielded", "tests=1", "curriculum=on"]


def test_a_stored_runtime_result_is_loaded_not_computed_again(make_cfg, tmp_path, monkeypatch):
    job = JobContext(make_cfg(*SMALL, f"paths.store={tmp_path}"), tmp_path, quiet=True)
    pretrained, _ = pretrain_stage.run(job)
    first, cached = runtime_stage.run(job, pretrained)
    assert not cached
    monkeypatch.setattr(runtime_stage, "adapt", lambda *a, **k: pytest.fail("computed again"))
    again, cached = runtime_stage.run(job, pretrained)
    assert cached
    for name in first.episodes._fields:
        np.testing.assert_array_equal(getattr(again.episodes, name),
                                      getattr(first.episodes, name))  # fmt: skip
    # another runtime setting is another key: computed
    cfg = make_cfg(*SMALL, f"paths.store={tmp_path}", "curriculum.runtime_epsilon=0.1")
    other = JobContext(cfg, tmp_path, quiet=True)
    with pytest.raises(pytest.fail.Exception, match="computed again"):
        runtime_stage.run(other, pretrained)
