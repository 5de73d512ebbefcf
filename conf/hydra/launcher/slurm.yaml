# hydra/launcher=slurm (pipelines/cluster.sh): Hydra's submitit SLURM launcher, every key of
# hydra/launcher=submitit_slurm, with a job that SLURM ends (scancel, its time limit, a lost node)
# handled as the parallel launcher handles a worker that dies (hydra_plugins/ffrepro_launcher,
# docs/cluster.md).
defaults:
  - submitit_slurm
_target_: hydra_plugins.ffrepro_launcher.slurm_launcher.SlurmLauncher
