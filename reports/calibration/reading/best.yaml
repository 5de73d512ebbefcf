# @package _global_
# The calibration's best reading (trial 75), from reports/calibration/summary.md.
schedule:
  periods:
  - - 0
    - 200
  - - 1
    - 200
  - - 0
    - 200
  - - 2
    - 200
  - - 0
    - 200
  - - 3
    - 200
  - - 0
    - 200
curriculum:
  n_e: ${ffrepro.with_cl:150,100}
  episodes_after: ${ffrepro.with_cl:2000,1000}
  runtime_epsilon: ${ffrepro.with_cl:0.0,0.0}
qlearning:
  num_envs: 4
  shared_updates: summed
  q_init: 1.0
  shield_aware_bootstrap: true
fear_field:
  n_steps: 50
  width_rule: last_mismatch
  reset_on_retrain: false
env:
  generator:
    holes: 0.14
exploration:
  checked_by: shield_and_fear_field
  buffer: runtime
shield:
  check: path
model:
  retrain_rule: since_mismatch
  keep_cut_short: false
