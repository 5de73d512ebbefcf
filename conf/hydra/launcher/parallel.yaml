# hydra/launcher=parallel (the default, conf/config.yaml): a multirun's jobs in local worker
# processes, n_jobs at a time (-1: one per core), with SIGINT, SIGTERM and a killed process handled
# as in one process (hydra_plugins/ffrepro_launcher, docs/running.md "Launchers").
# hydra/launcher=basic runs them one after another in the main process.
_target_: hydra_plugins.ffrepro_launcher.parallel_launcher.ParallelLauncher
n_jobs: 2
