# @package _global_
# The calibration search in seconds (its end-to-end test): generated 12 x 12 maps, 3 trials of two
# readings, the smoke run's short schedule and pretraining.
#   python -m ffrepro -m experiment=calibration_smoke    (report calibration_smoke)
defaults:
  - override /env: generated
  - override /agent: all
  - override /hydra/sweeper: calibration
  - override /hydra/launcher: parallel
env:
  generator:
    size: 12
tests: 2
schedule:
  periods: [[0, 10], [3, 15], [0, 10]]
curriculum:              # keys of both curriculum options; each uses its own
  n_e: 20
  tasks: 30
  episodes_after: 100
  episodes: 400
model:
  epochs: 20
  n_dataset: 100
  given_model_samples: 300
fear_field:
  n_steps: 100
metrics:
  bootstrap_resamples: 200
report:
  name: calibration_smoke
  fig8_forms: [none]
  fig9_episodes_per_period: 0
  job_figures: false
store:
  keep_pretraining_q_tables: true   # as the search's (experiment=calibration)
calibration:
  trial: null
  part: null
  study_name: calibration_smoke
  trials: 3
  batch_trials: 2
  startup_trials: 2
  sampler_seed: 0
  fit_maps: [1]
  heldout_maps: [2]
  heldout_tests: 3
  space:
    n_steps:
      key: fear_field.n_steps
      choices: [1, 100]
      default: 100
    checked_by:
      key: exploration.checked_by
      choices: [shield_and_fear_field, none]
      default: shield_and_fear_field
hydra:
  callbacks:
    sweep:
      _target_: ffrepro.calibration.callback.CalibrationCallback
