# hydra/sweeper=calibration: the calibration search of the config's calibration section (Optuna's
# ask/tell; each trial's jobs through the configured launcher), in one multirun.
_target_: hydra_plugins.ffrepro_calibration.CalibrationSweeper
max_batch_size: null
params: null                   # (the basic sweeper's; the search space is calibration.space)
