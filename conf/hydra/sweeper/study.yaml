# hydra/sweeper=study: the jobs of the config's study section (the robustness study: a replication
# over maps and seeds, then one factor at a time), in one multirun (ffrepro.robustness.grid).
_target_: hydra_plugins.ffrepro_study.StudySweeper
max_batch_size: null
params: null                   # (the basic sweeper's; the grid is the config's study section)
