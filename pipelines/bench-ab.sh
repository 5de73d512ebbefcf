#!/usr/bin/env bash
# A/B of the compiled loops' throughput: this checkout (B) against another commit (A), in one run.
#   bash pipelines/bench-ab.sh <commit> [rounds]      (default: 4 rounds)
# These machines' speed drifts by up to 2.5x within an hour (docs/speed.md), so A and B run at the
# same moment: `python -m ffrepro.bench` of each, one Numba thread and one core each (taskset),
# the cores swapped every round. It prints, per loop, the ratio B/A of the best runs and the
# median of the rounds' ratios (lane-steps/s: above 1, B is faster).
set -euo pipefail
cd "$(dirname "$0")/.."
[ $# -ge 1 ] || { echo "usage: bash pipelines/bench-ab.sh <commit> [rounds]" >&2; exit 2; }
rounds=${2:-4}
[[ "$rounds" =~ ^[1-9][0-9]*$ ]] || { echo "bench-ab: rounds=$rounds: a positive integer" >&2; exit 2; }
[ "$(nproc)" -ge 2 ] || { echo "bench-ab: needs two cores (A and B run at once)" >&2; exit 2; }
work=$(mktemp -d)
trap 'git worktree remove --force "$work/a" >/dev/null 2>&1 || true; rm -rf "$work"' EXIT
git worktree add --detach "$work/a" "$1" >/dev/null
export NUMBA_NUM_THREADS=1 OMP_NUM_THREADS=1 MLFLOW_DISABLE_TELEMETRY=true
a=$work/a/src b=$PWD/src
for src in "$a" "$b"; do PYTHONPATH=$src python -m ffrepro.warmup >/dev/null & done
wait
bench() {  # src core out
  PYTHONPATH=$1 taskset -c "$2" python -m ffrepro.bench --skip env retraining \
    --reference-episodes 16 --repeat 3 >"$3" 2>&1
}
for round in $(seq 1 "$rounds"); do
  ca=$(( (round + 1) % 2 )) cb=$(( round % 2 ))
  echo "bench-ab: round $round of $rounds (A on cpu$ca, B on cpu$cb)" >&2
  bench "$a" "$ca" "$work/A.$round" & bench "$b" "$cb" "$work/B.$round"
  wait
done
python - "$work" "$rounds" "$1" <<'EOF'
import re, statistics, sys
from pathlib import Path

work, rounds, commit = Path(sys.argv[1]), int(sys.argv[2]), sys.argv[3]
def rates(path):
    found = re.findall(r"^(\w+)_lane_steps_per_s: (\S+)$", path.read_text(), re.M)
    return {k: float(v) for k, v in found if not k.endswith("reference")}
a = [rates(work / f"A.{r}") for r in range(1, rounds + 1)]
b = [rates(work / f"B.{r}") for r in range(1, rounds + 1)]
print(f"B (this checkout) / A ({commit}), {rounds} rounds at once, one core each")
print(f"{'loop':20} {'best B/A':>9} {'median B/A':>11}  each round")
for loop in a[0]:
    best = max(x[loop] for x in b) / max(x[loop] for x in a)
    each = [y[loop] / x[loop] for x, y in zip(a, b)]
    print(f"{loop:20} {best:9.3f} {statistics.median(each):11.3f}  "
          + " ".join(f"{r:.3f}" for r in each))
EOF
