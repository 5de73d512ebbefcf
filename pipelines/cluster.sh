#!/usr/bin/env bash
# A sweep on a SLURM cluster, one job per (curriculum, seed), through hydra/launcher=slurm
# (submitit). The arguments are the sweep's overrides; none: the paper's sweep over three master
# seeds (agent=all curriculum=on,off seed=0,1,2). The cluster tests run exactly this
# (tests/cluster). The jobs log to your team's MLflow server (docs/cluster.md, "A team's MLflow
# server"): SQLite on a shared filesystem is not safe for many writers. FFREPRO_STORE, the store
# of results, must be on a filesystem all nodes see. Your site's settings:
#   PARTITION (cpu), ACCOUNT (none), CPUS (2 a job), MEM_GB (8), TIMEOUT_MIN (60 a job),
#   ARRAY_PARALLELISM (256: jobs running at once)
set -euo pipefail
cd "$(dirname "$0")/.."
: "${MLFLOW_TRACKING_URI:?set MLFLOW_TRACKING_URI to your MLflow server, e.g. http://mlflow-host:5000 (docs/cluster.md)}"
[ $# -gt 0 ] || set -- agent=all curriculum=on,off seed=0,1,2
python -m ffrepro -m "$@" \
  hydra/launcher=slurm \
  hydra.launcher.partition="${PARTITION:-cpu}" \
  ${ACCOUNT:+hydra.launcher.account="$ACCOUNT"} \
  hydra.launcher.cpus_per_task="${CPUS:-2}" hydra.launcher.mem_gb="${MEM_GB:-8}" \
  hydra.launcher.timeout_min="${TIMEOUT_MIN:-60}" \
  hydra.launcher.array_parallelism="${ARRAY_PARALLELISM:-256}"
