# @package _global_
# The robustness study in seconds (its end-to-end test): two generated 12 x 12 maps, one master
# seed, two factors and the convergence window, the smoke run's short schedule and pretraining.
#   python -m ffrepro -m experiment=robustness_smoke          (10 jobs; report robustness_smoke)
defaults:
  - override /env: generated
  - override /agent: all
  - override /hydra/sweeper: study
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
  name: robustness_smoke
  fig8_forms: [none]
  fig9_episodes_per_period: 0
  job_figures: false
study:
  factor: null
  level: null
  maps: [1, 2]
  seeds: [0]
  curricula: ["on", "off"]
  factor_maps: [1, 2]
  factors:
    shielded_exploration:
      key: exploration.checked_by
      levels: [shield_and_fear_field, none]
      variants: [adaptive]
    n_e:
      key: curriculum.n_e
      levels: [20, 10]
      curricula: ["on"]
    convergence_window:
      key: metrics.convergence_window
      levels: [10, 3]
      rerun: false
hydra:
  callbacks:
    sweep:
      _target_: ffrepro.robustness.callback.StudyCallback
