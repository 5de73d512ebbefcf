"""The best reading as a config group: a reading of the curriculum only applies with it."""

from hydra import compose, initialize_config_dir

from ffrepro import CONF_DIR
from ffrepro.calibration.report import write_reading


def test_best_reading_sets_its_values_and_a_curriculum_reading_only_with_cl(tmp_path):
    outcome = {
        "best": {"number": 7},
        "readings": {"eps": (["curriculum.runtime_epsilon=0.1"], True),
                     "window": (["fear_field.n_steps=1"], False),
                     "periods": (["schedule.periods=[[0,75],[3,75]]"], False)},
        "default_readings": {"eps": ["curriculum.runtime_epsilon=0.0"],
                             "window": ["fear_field.n_steps=800"],
                             "periods": ["schedule.periods=[[0,300],[3,300]]"]},
    }  # fmt: skip
    write_reading(tmp_path, outcome)
    for curriculum, epsilon in (("on", 0.1), ("off", 0.0)):
        with initialize_config_dir(config_dir=CONF_DIR, version_base="1.3"):
            cfg = compose("config", overrides=[
                f"curriculum={curriculum}", "+reading=best",
                f"hydra.searchpath=[file://{tmp_path}]"])  # fmt: skip
        assert cfg.curriculum.runtime_epsilon == epsilon
        assert cfg.fear_field.n_steps == 1
        assert list(map(list, cfg.schedule.periods)) == [[0, 75], [3, 75]]
