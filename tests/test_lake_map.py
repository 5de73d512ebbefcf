"""env=generated: the shipped generator as a config option, its maps cached in the result store
(issue 10). The shipped lake100 was made with --size 100 --holes 0.12 --seed 2024."""

import hashlib
import re
from importlib import resources

import pytest

from ffrepro import lake_map as lake_map_module
from ffrepro.config import ConfigError, validate
from ffrepro.context import JobContext
from ffrepro.envs.maps import load_map, map_hash, map_text


def shipped_text(name: str) -> str:
    return resources.files("ffrepro.maps").joinpath(f"{name}.txt").read_text()


def test_seed_2024_gives_exactly_the_shipped_lake100(make_cfg, tmp_path):
    cfg = make_cfg("env=generated", "env.generator.seed=2024", f"paths.store={tmp_path}")
    assert (cfg.env.generator.size, cfg.env.generator.holes) == (100, 0.12)
    desc = JobContext(cfg, tmp_path).desc
    assert desc == load_map("lake100")
    assert map_text(desc) == shipped_text("lake100")  # byte for byte
    # its content hash is the shipped file's
    assert map_hash(desc) == hashlib.sha256(shipped_text("lake100").encode()).hexdigest()[:16]


def test_a_generated_map_is_cached_in_the_store_by_its_parameters(make_cfg, tmp_path, monkeypatch):
    small = ["env=generated", "env.generator.size=12", f"paths.store={tmp_path}"]
    first = JobContext(make_cfg(*small), tmp_path).desc
    assert len(first) == 12 and len(list((tmp_path / "map").glob("*.npz"))) == 1

    def no_generation(*args, **kwargs):
        raise AssertionError("generated again")

    monkeypatch.setattr(lake_map_module, "generate", no_generation)
    assert JobContext(make_cfg(*small), tmp_path).desc == first  # from the store
    with pytest.raises(AssertionError, match="generated again"):  # other parameters: a new map
        JobContext(make_cfg(*small, "env.generator.seed=1"), tmp_path).desc  # noqa: B018


@pytest.mark.parametrize(
    "override, message",
    [
        ("env.generator.holes=0.5", "env.generator.holes=0.5: must be a number in [0, 0.5)"),
        ("env.generator.size=3", "env.generator.size=3: must be an integer in [6, 1000]"),
        ("env.generator.seed=-1", "env.generator.seed=-1: must be an integer in"),
        # 6 x 6 keeps 18 cells free around start and goal, 49% holes fill all the others
        ("env.generator.holes=0.49", "env.generator: no valid map in 1000 tries"),
    ],
)
def test_bad_generator_values_stop_with_the_key_named(make_cfg, tmp_path, override, message):
    cfg = make_cfg("env=generated", "env.generator.size=6", override, f"paths.store={tmp_path}")
    with pytest.raises(ConfigError, match=re.escape(message)):
        validate(cfg)
