#!/usr/bin/env bash
# The paper's sweep over three master seeds on a SLURM cluster, one job per (curriculum, seed).
# Set the partition (and account, if your site needs one) for your cluster.
set -euo pipefail
cd "$(dirname "$0")/.."
python -m ffrepro -m agent=all curriculum=on,off seed=0,1,2 \
  hydra/launcher=submitit_slurm \
  hydra.launcher.partition="${PARTITION:-cpu}" \
  hydra.launcher.cpus_per_task=2 hydra.launcher.mem_gb=8 hydra.launcher.timeout_min=60 "$@"
