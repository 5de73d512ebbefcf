# @package _global_
# The whole pipeline in seconds (CI): the small lake, 2 tests, a short schedule, all four variants,
# both curricula:  python -m ffrepro -m experiment=smoke
defaults:
  - override /env: lake12
  - override /agent: all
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
hydra:
  sweeper:
    params:
      curriculum: on,off
