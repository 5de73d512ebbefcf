#!/usr/bin/env bash
# Install ffrepro with its dev extras (the exact versions of constraints.txt), then run the test
# suite. CI runs exactly this (.ci/run).
set -euo pipefail
cd "$(dirname "$0")/.."
python -m pip install --quiet --disable-pip-version-check -c constraints.txt -e ".[dev]"
python -m ffrepro.warmup  # the Numba cache compiled once, not by the first jobs of each worker
python -m pytest "$@"
