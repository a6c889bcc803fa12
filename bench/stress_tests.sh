#!/usr/bin/env bash
# The timing-heavy test files, N runs in a row (default 20), with two busy loops competing for
# the two cores. Prints one line per run and the pass count; exit 0 only if every run passed.
#   bench/stress_tests.sh [N] [extra pytest args...]
set -uo pipefail
cd "$(dirname "$0")/.."
N=${1:-20}
shift || true
FILES=(tests/test_daemon.py tests/test_vicon.py tests/test_fleet.py tests/test_telemetry.py tests/test_coroware.py
       tests/test_recorder_quiet.py)
PY=${PYTHON:-python3}

busy=()
cleanup() { for p in "${busy[@]}"; do kill "$p" 2>/dev/null; done; wait "${busy[@]}" 2>/dev/null; }
trap cleanup EXIT
trap 'exit 130' INT TERM
for _ in 1 2; do
    ( while :; do :; done ) &
    busy+=($!)
done

pass=0
for i in $(seq 1 "$N"); do
    start=$(date +%s)
    out=$(timeout 900 "$PY" -m pytest -q -x -p no:cacheprovider "${FILES[@]}" "$@" 2>&1)
    rc=$?
    summary=$(printf '%s\n' "$out" | tail -n 1)
    if [ "$rc" -eq 0 ]; then
        pass=$((pass + 1))
    else
        printf '%s\n' "$out" | grep -E '^(FAILED|ERROR)|Error|assert' | head -n 8
    fi
    printf 'run %d/%d: rc=%d %ss load %s :: %s\n' "$i" "$N" "$rc" "$(( $(date +%s) - start ))" \
        "$(cut -d' ' -f1 /proc/loadavg)" "$summary"
done
echo "passed $pass of $N runs with two busy loops"
[ "$pass" -eq "$N" ]
