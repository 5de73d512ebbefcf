#!/usr/bin/env bash
# Install ffrepro (the exact versions of constraints.txt), then run the paper's experiment:
# 4 variants x curriculum on/off, 50 tests each, on the 100 x 100 lake (about 23 s on 2 cores,
# after about 80 s of compiling ahead on a fresh install).
# Extra arguments go to Hydra.
set -euo pipefail
cd "$(dirname "$0")/.."
python -m pip install --quiet --disable-pip-version-check -c constraints.txt -e .
python -m ffrepro.warmup  # compile ahead, both halves at once (nothing to do on a warm cache)
python -m ffrepro -m agent=all curriculum=on,off "$@"
