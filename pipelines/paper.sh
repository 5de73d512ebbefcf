#!/usr/bin/env bash
# Install ffrepro, then run the main job with the paper's settings. Extra arguments go to Hydra.
set -euo pipefail
cd "$(dirname "$0")/.."
python -m pip install --quiet --disable-pip-version-check -e .
python -m ffrepro "$@"
