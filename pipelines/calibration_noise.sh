#!/usr/bin/env bash
# How noisy is the calibration's objective at a given number of tests? The method's reading (the
# first trial) on the calibration's fitted maps (generated 1-3), all four variants in both
# curricula, for each master seed and tests count; prints each distance (docs/calibration.md,
# "Tests per trial"). Installs first, like the other pipelines. Variables: SEEDS, TESTS, OUT.
set -euo pipefail
cd "$(dirname "$0")/.."
python -m pip install --quiet --disable-pip-version-check -c constraints.txt -e .
SEEDS=${SEEDS:-"0 1 2"}
TESTS=${TESTS:-"10 20 50"}
OUT=${OUT:-multirun/calibration_noise}
mkdir -p "$OUT"
for seed in $SEEDS; do
  for tests in $TESTS; do
    dir="$OUT/tests${tests}_seed${seed}"
    python -m ffrepro -m env=generated env.generator.seed=1,2,3 agent=all curriculum=on,off \
      tests="$tests" seed="$seed" report.name="calibration_noise/tests${tests}_seed${seed}" \
      'report.fig8_forms=[none]' report.fig9_episodes_per_period=0 report.job_figures=false \
      hydra.sweep.dir="$dir" > "$dir.log" 2>&1 || { echo "failed: see $dir.log" >&2; exit 1; }
    python - "$dir" "$tests" "$seed" <<'PY'
import json, sys
from pathlib import Path
from ffrepro.calibration.search import scored
folder, tests, seed = sys.argv[1:]
r = scored([json.loads(p.read_text()) for p in Path(folder).glob("*/summary.json")])
print(f"tests={tests} seed={seed} distance={r['distance']:.4f} "
      f"share_distance={r['share_distance']:.3f}", flush=True)
PY
  done
done
