#!/usr/bin/env bash
# Install ffrepro (the exact versions of constraints.txt), then run the calibration search: Optuna
# trials over the paper's open readings on generated maps 1-3, then the best reading and the
# defaults on held-out maps; the report is reports/calibration/. Extra arguments go to Hydra. Run it
# again after an interruption: the same Optuna study continues (its SQLite is in the result store).
set -euo pipefail
cd "$(dirname "$0")/.."
python -m pip install --quiet --disable-pip-version-check -c constraints.txt -e .
python -m ffrepro -m experiment=calibration "$@"
