#!/usr/bin/env bash
# The whole pipeline on the small lake in well under a minute (what CI's smoke test runs).
set -euo pipefail
cd "$(dirname "$0")/.."
python -m ffrepro -m experiment=smoke "$@"
