#!/usr/bin/env bash
# Install ffrepro (the exact versions of constraints.txt), then run the robustness study: 131 jobs
# (16 generated maps x master seed 0 at the defaults, then one factor at a time on 3 of the maps),
# two at a time (docs/robustness.md); the report is reports/robustness/. Extra arguments go to
# Hydra. Run it again after an interruption: finished jobs' results come from the store.
set -euo pipefail
cd "$(dirname "$0")/.."
python -m pip install --quiet --disable-pip-version-check -c constraints.txt -e .
python -m ffrepro -m experiment=robustness "$@"
