"""The calibration's readings: parsing, their defaults, their overrides per job."""

import pytest
from omegaconf import OmegaConf

from ffrepro.calibration import space
from ffrepro.calibration.search import (
    CalibrationError,
    check,
    check_defaults,
    heldout_fixed,
    progress_line,
)


def readings(**entries):
    return space.readings(OmegaConf.create(entries))


def test_each_kind_gives_its_overrides():
    rs = readings(
        periods={"int": [50, 300], "step": 25, "default": 300,
                 "override": "schedule.periods=[[0,{value}],[3,{value}]]"},
        n_e={"key": "curriculum.n_e", "int": [50, 200], "step": 25, "default": 100,
             "curricula": ["on"]},
        holes={"key": "env.generator.holes", "float": [0.08, 0.18], "step": 0.02,
               "default": 0.12},
        shielded={"key": "fear_field.reset_on_retrain", "choices": [True, False], "default": True},
        instances={"options": {"one": ["qlearning.num_envs=1"],
                               "sixteen": ["qlearning.num_envs=16", "x.updates=averaged"]},
                   "default": "one"},
    )
    params = {"periods": 75, "n_e": 50, "holes": 0.14, "shielded": False, "instances": "sixteen"}
    assert space.overrides(rs, params, "on") == [
        "schedule.periods=[[0,75],[3,75]]", "curriculum.n_e=50", "env.generator.holes=0.14",
        "fear_field.reset_on_retrain=false", "qlearning.num_envs=16", "x.updates=averaged"]
    assert "curriculum.n_e=50" not in space.overrides(rs, params, "off")  # CL only
    assert space.defaults(rs) == {"periods": 300, "n_e": 100, "holes": 0.12, "shielded": True,
                                  "instances": "one"}


@pytest.mark.parametrize("entry, says", [
    ({"key": "a.b", "choices": [1, 2], "default": 3}, "space.x.default=3"),
    ({"key": "a.b", "int": [50, 300], "step": 25, "default": 60}, "space.x.default=60"),
    ({"key": "a.b", "float": [0.08, 0.18], "step": 0.02, "default": 0.13}, "default=0.13"),
    ({"key": "a.b", "int": [5, 1], "default": 3}, "space.x.int"),
    ({"key": "a.b", "choices": [1, 2], "int": [1, 2], "default": 1}, "exactly one"),
    ({"choices": [1, 2], "default": 1}, "space.x: give the config key"),
    ({"key": "a.b", "choices": [1, 1], "default": 1}, "distinct"),
    ({"key": "a.b", "choices": [1, 2]}, "space.x.default: missing"),
    ({"key": "a.b", "choices": [1, 2], "default": 1, "curricula": ["maybe"]}, "space.x.curricula"),
])
def test_a_bad_entry_is_refused_naming_its_key(entry, says):
    with pytest.raises(space.SpaceError, match=says.replace(".", r"\.").replace("[", r"\[")):
        readings(x=entry)


def section(**changes):
    base = {"study_name": "s", "sampler_seed": 0, "trials": 3, "batch_trials": 1,
            "startup_trials": 1, "fit_maps": [1],
            "heldout_maps": [2, "lake100"],
            "space": {"x": {"key": "a.b", "choices": [1, 2], "default": 1}}}
    return OmegaConf.create(base | changes)


@pytest.mark.parametrize("changes, says", [
    ({"trials": 0}, "calibration.trials=0"),
    ({"batch_trials": True}, "calibration.batch_trials=True"),
    ({"fit_maps": []}, "calibration.fit_maps: give at least one"),
    ({"heldout_maps": [2, 2]}, "given twice"),
    ({"heldout_maps": ["abc"]}, "'abc' is neither"),
    ({"heldout_maps": [1]}, r"\['1'\] also fitted"),
    ({"heldout_tests": 0}, r"calibration.heldout_tests=0: must be an integer in \[1, 10000\], or"),
    ({"heldout_tests": "many"}, "calibration.heldout_tests='many'"),
    # issue 24: counts with an upper bound; a study name that would lead out of the store
    ({"trials": 10**12}, "calibration.trials=1000000000000: must be an integer in .1, 10000.$"),
    ({"heldout_tests": 10**12}, "calibration.heldout_tests=1000000000000: must be an integer "
     "in .1, 10000."),
    ({"study_name": "../../x"}, "calibration.study_name='../../x': must be a name inside"),
    ({"study_name": "/tmp/x"}, "calibration.study_name='/tmp/x': is an absolute path"),
    ({"study_name": ""}, "calibration.study_name='': must be a name inside"),
    ({"study_name": "."}, "calibration.study_name='.': must name a file"),
    ({"study_name": "a\x01"}, r"calibration.study_name='a\\x01': contains the control"),
])
def test_a_bad_section_is_refused_naming_its_key(changes, says):
    with pytest.raises(CalibrationError, match=says):
        check(section(**changes))


def test_progress_line():
    assert progress_line(12, 80, (7, 0.41234), 303.0, 10) == (
        "calibration: 12 of 80 trials done in 5 min 03 s, best 0.412 (trial 7), "
        "about 34 min 20 s left")  # 303 s / 10 trials x 68 left = 2060 s
    assert progress_line(80, 80, (7, 0.4), 60.0, 80).endswith("best 0.400 (trial 7)")


def test_a_default_that_is_not_the_configs_is_refused(make_cfg):
    cfg = make_cfg("experiment=calibration")
    check_defaults(cfg, check(cfg.calibration))  # the shipped search starts at the method
    cfg.calibration.space.n_steps.default = 200
    with pytest.raises(CalibrationError, match=r"space\.n_steps\.default=200: the config has "
                       r"fear_field\.n_steps=800"):
        check_defaults(cfg, check(cfg.calibration))


def test_the_held_out_jobs_take_their_own_tests_in_place_of_the_trials():
    fixed = ["experiment=calibration", "tests=10", "report.name=x"]
    assert heldout_fixed(fixed, None) == fixed
    assert heldout_fixed(fixed, 50) == ["experiment=calibration", "report.name=x", "tests=50"]
    assert heldout_fixed(["+tests=3", "seed=1"], 50) == ["seed=1", "tests=50"]
