# ffrepro's recipe. Every value is the paper's (Table 3) or docs/method.md's unless a comment says otherwise.
#   python -m ffrepro [stage=...] [group=option ...] [key=value ...]
defaults:
  - _self_
  - env: lake100
  - agent: all
  - curriculum: "on"
  - schedule: paper
  - model: paper
  - tracking: sqlite
  - experiment: paper
  - debug: null
  - override hydra/launcher: parallel  # a multirun's jobs two at a time (basic: one by one)

stage: all            # all = pretrain -> runtime -> metrics -> figures; one of them; report; map
seed: 0               # master seed: every test's seed derives from it
tests: 50             # N_tests, independent repetitions per job (§7.1)

paths:
  # content-addressed results: the pretraining cache and what each stage leaves for the next
  store: ${oc.env:FFREPRO_STORE,${hydra:runtime.cwd}/.ffrepro}

store:                # what the result store keeps (python -m ffrepro.store du | verify | gc)
  keep_q_tables: false           # also each job's final runtime Q-tables (V x T x S x 4, float64;
                                 # no stage reads them)
  keep_pretraining_q_tables: false   # keep the pretrainings' Q-tables (T x S x 4, float64: most of
                                 # the store) after the sweep; false: its end removes those its
                                 # jobs used, and a later job whose runtime is not stored pretrains
                                 # again (the same numbers)

report:               # the sweep's report (reports/<name>/), method §10-11
  dir: ${hydra:runtime.cwd}/reports
  name: null                     # default: the sweep's folder name (date_time)
  sweep: latest                  # stage=report: latest, an MLflow parent run id, or a sweep folder
  fig8_forms: [none, eq15]       # extra dense-reward forms the curriculum-off job pretrains for Fig. 8
  fig9_episodes_per_period: 60   # length of each period of the Fig. 9 trace run (0: no Fig. 9)
  job_figures: true              # each job's own PNGs (false: only the data the report draws)

metrics:              # method §10
  convergence_window: 10         # w consecutive goal episodes = converged
  bootstrap_resamples: 2000
  confidence: 0.95
  bootstrap_seed: 0
  claims:                        # what each claim compares (method §11, ffrepro.report.claims)
    h4_rivals: [q, shielded, fear_field]  # H4: the variants adaptive exploration must be ahead
                                 # of (the paper's other three; a variant of one's own is in
                                 # every table but no claim unless named here)

qlearning:            # §3.3, Table 3 "Agent"
  alpha: 0.4
  gamma: 0.999
  q_init: 0.0
  shield_aware_bootstrap: true   # method §2: max over shield-allowed actions in s'
  num_envs: 4                    # parallel instances per test sharing one Q-table (§7; not published)
  shared_updates: summed         # method §2: the num_envs instances' colliding updates of one step
                                 # add up; averaged = they are averaged (no k * alpha > 2 overshoot)

shield:               # §3.4, Table 3 "Rewards"
  feedback_shield: -10.0         # virtual s -> s reward of a proposal the shield blocks
  feedback_fear_field: -2.0      # ... that only the Fear Field blocks
  check: path                    # method §4: a hole on the predicted path blocks the action;
                                 # next_state = only a hole at the predicted next state (Eq. 9)

fear_field:           # §5, Algorithm 1, Table 3 "Fear field"
  n_steps: 800                   # sliding window of the width (Eq. 8)
  lambda_bar: 0                  # mismatch threshold, strict: error > lambda_bar
  safety_factor: 1.0             # alpha_j >= 1 (Eq. 5)
  reset_on_retrain: false        # method §9: widths survive a retraining; true = both drop to 0
                                 # ("null (as happens when the model is being updated)", Eq. 8)
  width_rule: window_max         # method §5: the largest width of the window (Eq. 8);
                                 # last_mismatch = the last mismatch's until n_steps steps agree
                                 # (Algorithm 1, line 10); current = the current step's
                                 # (Algorithm 1's ">=" with lambda 0: every step a mismatch)

exploration:          # §5.2, Algorithm 2, Table 3 "Adaptive exploration"
  k_b: 20                        # visited-states FIFO size
  n_loop: 3                      # mode count that triggers exploration
  epsilon_adapt: 0.1
  checked_by: shield_and_fear_field  # method §6: what checks a random proposal; shield = the
                                 # shield alone; none = it runs unchecked (the attribution reading)
  buffer: episode                # method §6: the visited-states FIFO emptied each episode;
                                 # runtime = kept for the whole runtime (Algorithm 2)

hydra:
  job:
    name: ffrepro
    chdir: false
  callbacks:
    sweep:
      _target_: ffrepro.sweep.SweepCallback
  run:                           # ffrepro.fresh: a folder of its own, -2, -3 ... within one second
    dir: ${ffrepro.fresh:outputs/${now:%Y-%m-%d}/${now:%H-%M-%S}}
  sweep:
    dir: ${ffrepro.fresh:multirun/${now:%Y-%m-%d}/${now:%H-%M-%S}}
    subdir: ${hydra.job.num}
