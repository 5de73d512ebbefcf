# @package _global_
# The calibration search: how close can any defensible reading of the paper get to its Table 2?
#   python -m ffrepro -m experiment=calibration   (or bash pipelines/calibration.sh)
# One multirun (hydra/sweeper=calibration: Optuna's ask/tell, ffrepro.calibration.search). A trial
# is one reading: all four variants in both curricula on the fitted maps; its distance is the mean
# over Table 2's 8 cells of |log10(ours / paper)|. Then the best reading and the defaults run on
# the held-out maps. The report is reports/calibration/ (ffrepro.calibration.report).
defaults:
  - override /env: generated
  - override /agent: all
  - override /hydra/sweeper: calibration
  - override /hydra/launcher: parallel   # 2 jobs at a time (the default)
tests: 10                       # per job of a trial: the objective's spread over master seeds is
                                # 0.04 at 10 tests and 0.03 at 50, while readings move it by tenths
                                # (docs/calibration.md, "Tests per trial"); 50 would cost 5x
report:
  name: calibration
  fig8_forms: [none]            # the calibration reads Table 2 and the claims, no Fig. 8
  fig9_episodes_per_period: 0   # no Fig. 9 trace
  job_figures: false            # no per-job PNGs
store:
  keep_pretraining_q_tables: true   # a resumed or extended search reuses the trials' pretrainings
calibration:
  trial: null                   # a job's labels, set by the sweeper: its trial number,
  part: null                    # and fit | heldout_defaults | heldout_best
  study_name: calibration       # the Optuna study in <store>/calibration/<study_name>.db: the
                                # same command again continues it (a new name starts afresh)
  trials: 80                    # COMPLETE trials to reach (the first is the defaults)
  batch_trials: 2               # trials asked at a time (their jobs share the launcher's workers)
  startup_trials: 10            # TPE's random trials before it models the ones done
  sampler_seed: 0
  fit_maps: [1, 2, 3]           # env.generator.seed of the maps the trials are scored on
  heldout_maps: [4, 5, 6, 7, 8, lake100]   # no trial sees them: the best reading's check
  heldout_tests: 50             # tests per held-out job (the paper's N_tests; null: the trials')
  # The readings (ffrepro.calibration.space). Each is a choice the paper leaves open; its default
  # (the first trial) is the method's (docs/method.md, docs/deviations.md).
  space:
    period_episodes:            # §7.1 gives the schedule's slip levels, not the periods' lengths:
      int: [50, 300]            # equal periods; Table 2's digits constrain the steps performed
      step: 25
      default: 300
      override: schedule.periods=[[0,{value}],[1,{value}],[0,{value}],[2,{value}],[0,{value}],[3,{value}],[0,{value}]]
    n_e:                        # episodes per curriculum task: not published (method §8)
      key: curriculum.n_e
      int: [50, 200]
      step: 25
      default: 100
      curricula: ["on"]
    episodes_after:             # episodes from the start once the curriculum is done: not published
      key: curriculum.episodes_after
      choices: [0, 500, 1000, 2000]
      default: 1000
      curricula: ["on"]
    instances:                  # parallel instances sharing one Q-table (§7 "several instances",
      options:                  # their number not published) and how one step's colliding updates
        summed_1: [qlearning.num_envs=1, qlearning.shared_updates=summed]      # combine: summed
        summed_2: [qlearning.num_envs=2, qlearning.shared_updates=summed]      # diverges past
        summed_4: [qlearning.num_envs=4, qlearning.shared_updates=summed]      # k alpha > 2, so
        averaged_4: [qlearning.num_envs=4, qlearning.shared_updates=averaged]  # more instances
        averaged_8: [qlearning.num_envs=8, qlearning.shared_updates=averaged]  # only averaged
        averaged_16: [qlearning.num_envs=16, qlearning.shared_updates=averaged]
      default: summed_4
    q_init:                     # Table 3 gives none: zeros, or an optimistic 1 (the goal reward)
      key: qlearning.q_init
      choices: [0.0, 1.0]
      default: 0.0
    n_steps:                    # the Fear Field's window (Table 3: 800; Algorithm 1 reads as 1 too)
      key: fear_field.n_steps
      choices: [1, 50, 200, 800]
      default: 800
    holes:                      # the generated maps' hole fraction (lake100's is 0.12; §7.1 shows one map)
      key: env.generator.holes
      float: [0.08, 0.18]
      step: 0.02
      default: 0.12
    checked_by:                 # §8.2 attributes unsafe states to exploration: what checks a
      key: exploration.checked_by   # random proposal (both checks, the shield alone, nothing)?
      choices: [shield_and_fear_field, shield, none]
      default: shield_and_fear_field
    buffer:                     # Algorithm 2 initialises the visited-states FIFO once, "while runtime"
      key: exploration.buffer
      choices: [episode, runtime]
      default: episode
    width_rule:                 # Eq. 8's window maximum, Algorithm 1's last mismatch, or its >= literally
      key: fear_field.width_rule
      choices: [window_max, last_mismatch, current]
      default: window_max
    shield_check:               # the whole predicted path, or Eq. 9's predicted next state only
      key: shield.check
      choices: [path, next_state]
      default: path
    retrain_rule:               # retrain n_dataset samples after a mismatch, or Algorithm 1's timer
      key: model.retrain_rule   # t = t_LastTrain + n_Dataset
      choices: [since_mismatch, timer]
      default: since_mismatch
    keep_cut_short:             # "Save last n_Steps steps data": also the motions cut short?
      key: model.keep_cut_short
      choices: [false, true]
      default: false
    reset_on_retrain:           # Eq. 8: "null (as happens when the model is being updated)"
      key: fear_field.reset_on_retrain
      choices: [false, true]
      default: false
    runtime_epsilon:            # Table 3's CL epsilon 0.1 "over the whole learning process"
      key: curriculum.runtime_epsilon   # (the variants without adaptive exploration, with CL)
      choices: [0.0, 0.1]
      default: 0.0
      curricula: ["on"]
    shield_aware_bootstrap:     # method §2: the bootstrap's max over shield-allowed actions
      key: qlearning.shield_aware_bootstrap
      choices: [true, false]
      default: true
hydra:
  callbacks:
    sweep:                      # the sweep's callback, with the calibration's report
      _target_: ffrepro.calibration.callback.CalibrationCallback
