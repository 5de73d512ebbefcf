# @package _global_
# The robustness study (issue 11): which of the paper's claims survive the choices it did not
# publish.   python -m ffrepro -m experiment=robustness   (or bash pipelines/robustness.sh)
# One multirun (hydra/sweeper=study expands the study section below), both curricula:
#   replication: 16 generated 100 x 100 maps, master seed 0, at the defaults    32 jobs
#   one factor at a time, on maps 1-3 with master seed 0:                      99 jobs
# 131 jobs; the report is reports/robustness/ (ffrepro.robustness). The replication alone, on
# other maps: study.maps=[9,10,...] study.factors=null report.name=<another name> (docs/robustness.md).
defaults:
  - override /env: generated
  - override /agent: all
  - override /hydra/sweeper: study
  - override /hydra/launcher: parallel   # 2 jobs at a time (the default)
report:
  name: robustness
  fig8_forms: [none]            # H1 reads the no-dense-reward pretraining; eq15 only draws Fig. 8
  fig9_episodes_per_period: 0   # no Fig. 9 trace (the study draws no Fig. 9)
  job_figures: false            # no per-job PNGs
study:
  factor: null                  # a job's labels, set by the sweeper (null: the replication)
  level: null
  maps: [1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16]   # env.generator.seed of the
                                # replication (2024 is lake100); one seed: verdicts count maps
  seeds: [0]                    # master seeds of the replication; the factors run with the first
  curricula: ["on", "off"]
  factor_maps: [1, 2, 3]        # the maps each factor's levels run on
  factors:                      # key: what a level sets; levels: the default (the replication)
                                # first; null: no factors (study.factors={} would merge into these)
    slip3_episodes:             # the slip-3 period's length (the others stay 300)
      levels: [300, 1000]
      override: schedule.periods=[[0,300],[1,300],[0,300],[2,300],[0,300],[3,{level}],[0,300]]
    checked_by:                 # what checks a random proposal (method §6)
      key: exploration.checked_by
      levels: [shield_and_fear_field, shield, none]
      variants: [adaptive]      # with runtime_epsilon 0 only adaptive exploration explores
    buffer:                     # adaptive exploration's visited-states FIFO: per episode or runtime
      key: exploration.buffer
      levels: [episode, runtime]
      variants: [adaptive]
    width_rule:                 # the Fear Field's width: Eq. 8, the last mismatch, the current step
      key: fear_field.width_rule
      levels: [window_max, last_mismatch, current]
      variants: [fear_field, adaptive]   # the variants with a Fear Field
    reset_on_retrain:
      key: fear_field.reset_on_retrain
      levels: [false, true]
      variants: [fear_field, adaptive]
    runtime_epsilon:            # Table 3's 0.1 with CL; adaptive exploration's own replaces it
      key: curriculum.runtime_epsilon
      levels: [0.0, 0.1]
      variants: [q, shielded, fear_field]
      curricula: ["on"]
    shield_check:               # the whole predicted path, or Eq. 9's next state (pretraining too)
      key: shield.check
      levels: [path, next_state]
    retrain_rule:               # Algorithm 1's timer (runtime only: the variants with a model)
      key: model.retrain_rule
      levels: [since_mismatch, timer]
      variants: [shielded, fear_field, adaptive]
    keep_cut_short:             # cut-short motions as model samples (the given model's too)
      key: model.keep_cut_short
      levels: [false, true]
    shared_updates:             # the instances' colliding updates of one step: summed or averaged
      key: qlearning.shared_updates
      levels: [summed, averaged]
    n_e:
      key: curriculum.n_e
      levels: [100, 50, 200]
      curricula: ["on"]         # only the curriculum has tasks
    num_envs:                   # instances sharing a Q-table; beyond 4 with averaged updates: 16
      key: qlearning.num_envs   # summed ones diverge (k alpha > 2, method §2), and a non-finite
      levels: [4, 1, 16]        # result is not stored (with 1 instance nothing collides)
      also: [qlearning.shared_updates=averaged]
    holes:
      key: env.generator.holes  # the hole fraction of the generated maps
      levels: [0.12, 0.08, 0.18]
    convergence_window:
      key: metrics.convergence_window
      levels: [10, 3, 20]
      rerun: false              # from the default jobs' stored runtime results, no job of its own
hydra:
  callbacks:
    sweep:                      # the sweep's callback, with the study's progress line and report
      _target_: ffrepro.robustness.callback.StudyCallback
