#!/usr/bin/env bash
# Run CI (.ci/run) from fresh clones of this repository N times in a row (default 10), with every core
# kept busy by a CPU hog that this script starts and stops by its PID.  Prints each run's verdict and
# the names of the tests that failed, then "passed K of N"; exits 0 only when every run passed.
#   bash scripts/stress-ci.sh [N]
set -euo pipefail
n="${1:-10}"
repo=$(cd "$(dirname "$0")/.." && pwd)
work=$(mktemp -d "${TMPDIR:-/tmp}/pug-stress.XXXXXX")
hogs=()
stop_hogs() {
  for pid in "${hogs[@]}"; do kill "$pid" 2>/dev/null || true; done
  for pid in "${hogs[@]}"; do wait "$pid" 2>/dev/null || true; done
  hogs=()
}
trap stop_hogs EXIT
trap 'stop_hogs; exit 130' INT TERM
for _ in $(seq "$(nproc)"); do
  python3 -c 'while True: pass' &
  hogs+=("$!")
done
echo "CPU hogs on $(nproc) cores: pids ${hogs[*]}; clones of $(git -C "$repo" rev-parse --short HEAD) in $work"
passed=0
for i in $(seq "$n"); do
  dir="$work/run-$i"
  git clone -q "$repo" "$dir"
  start=$(date +%s)
  if (cd "$dir" && bash .ci/run) >"$dir.log" 2>&1; then
    passed=$((passed + 1))
    verdict=pass
  else
    verdict=FAIL
  fi
  echo "run $i/$n: $verdict in $(($(date +%s) - start)) s ($(grep -Eo '[0-9]+ passed[^=]*' "$dir.log" | tail -1))"
  grep -E '^(FAILED|ERROR) ' "$dir.log" | sed 's/^/    /' || true
  rm -rf "$dir"  # the log stays beside it
done
echo "passed $passed of $n (logs: $work/run-*.log)"
[ "$passed" -eq "$n" ]
