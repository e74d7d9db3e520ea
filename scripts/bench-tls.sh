#!/usr/bin/env bash
# What mutual TLS costs: the dispatch rate (`coordinator bench-dispatch`) and
# the River build (`coordinator submit jobs/river.toml`) over plain TCP and over
# TLS with access control (a throwaway CA; local workers under the
# coordinator's identity), rounds alternating so a noisy machine's drift hits
# both alike. Medians are printed.
# Usage: scripts/bench-tls.sh BIN_DIR [ROUNDS]   (BIN_DIR holds coordinator and worker)
set -euo pipefail
cd "$(dirname "$0")/.."
bin="${1:?usage: scripts/bench-tls.sh BIN_DIR [ROUNDS]}"
rounds="${2:-3}"
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
"$bin/coordinator" certs init "$work/ca" >/dev/null
"$bin/coordinator" certs issue "$work/ca" coord --role coordinator >/dev/null 2>&1

median() { sort -g | awk '{v[NR]=$1} END {print (NR%2) ? v[(NR+1)/2] : (v[NR/2]+v[NR/2+1])/2}'; }

for ((r = 1; r <= rounds; r++)); do
  for label in tcp tls; do
    flags=()
    [ "$label" = tls ] && flags=(--tls "$work/ca/coord")
    if LEAP_WORKER="$bin/worker" "$bin/coordinator" bench-dispatch --jobs 100000 --workers 2 --slots 64 --json "${flags[@]}" \
      > "$work/out" 2> "$work/err"; then
      python3 scripts/jobs_per_second.py < "$work/out" >> "$work/dispatch-$label"
    else
      # Counted, not hidden: a failed run is reported with its last words.
      echo "round $r, $label: bench-dispatch failed:" >&2
      grep -v '^progress' "$work/err" | tail -5 >&2
      echo "$r" >> "$work/failed-$label"
    fi
    out="$work/river-$label-$r"
    start=$(date +%s.%N)
    LEAP_WORKER="$bin/worker" "$bin/coordinator" submit jobs/river.toml --out "$out" --workers 2 "${flags[@]}" >/dev/null 2>&1
    echo "$(date +%s.%N) - $start" | bc -l >> "$work/river-$label"
    rm -rf "$out"
  done
done

for f in "$work"/failed-*; do [ -e "$f" ] && echo "$(basename "$f") in rounds: $(tr "\n" " " < "$f")"; done
for f in "$work"/dispatch-* "$work"/river-tcp "$work"/river-tls; do echo "$(basename "$f"): $(tr "\n" " " < "$f")"; done
echo "medians of $rounds rounds (alternating tcp/tls):"
printf '%-4s %16s %16s\n' "" "dispatch jobs/s" "river build s"
for label in tcp tls; do
  printf '%-4s %16.0f %16.2f\n' "$label" "$(median < "$work/dispatch-$label")" "$(median < "$work/river-$label")"
done
