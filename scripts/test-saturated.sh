#!/usr/bin/env bash
# The multi-host and security end-to-end tests, RUNS times in a row (default
# 5), with every core kept busy by other processes the whole time: what a
# loaded CI machine does to their deadlines. Uses the test command's build
# (scripts/cargo.sh). Usage: scripts/test-saturated.sh [RUNS]
set -euo pipefail
cd "$(dirname "$0")/.."
runs="${1:-5}"
scripts/cargo.sh test --test tests --no-run > /dev/null 2>&1
busy=()
for _ in $(seq "$(nproc)"); do
    (while :; do :; done) &
    busy+=("$!")
done
trap 'kill "${busy[@]}" 2> /dev/null' EXIT
log="$(mktemp)"
for run in $(seq "$runs"); do
    start=$SECONDS
    if scripts/cargo.sh test --test tests -- multi_host security > "$log" 2>&1; then
        echo "run $run: ok in $((SECONDS - start)) s: $(grep 'test result' "$log")"
    else
        echo "run $run: FAILED after $((SECONDS - start)) s"
        grep -E "FAILED|panicked" "$log" | head -5
        exit 1
    fi
done
