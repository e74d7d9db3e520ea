#!/usr/bin/env bash
# Compares two builds of the binaries side by side, in one run on one machine:
# their sizes, the dispatch rate (`coordinator bench-dispatch`) and the River
# build (`coordinator submit jobs/river.toml`), rounds alternating between the
# two so drift of a noisy machine hits both alike. Medians are printed.
# Usage: scripts/bench-binaries.sh BEFORE_DIR AFTER_DIR [ROUNDS]
#   (each DIR holds `coordinator` and `worker`, e.g. a target's release/ folder)
set -euo pipefail
cd "$(dirname "$0")/.."
before="${1:?usage: scripts/bench-binaries.sh BEFORE_DIR AFTER_DIR [ROUNDS]}"
after="${2:?usage: scripts/bench-binaries.sh BEFORE_DIR AFTER_DIR [ROUNDS]}"
rounds="${3:-3}"
for d in "$before" "$after"; do
  for b in coordinator worker; do
    [ -x "$d/$b" ] || { echo "no $d/$b: build it first (cargo build --release)" >&2; exit 1; }
  done
done
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT

median() { sort -g | awk '{v[NR]=$1} END {print (NR%2) ? v[(NR+1)/2] : (v[NR/2]+v[NR/2+1])/2}'; }

for label in before after; do
  d="$before"; [ "$label" = after ] && d="$after"
  printf '%-7s coordinator %6.1f MB, worker %6.1f MB\n' "$label" \
    "$(echo "$(stat -c %s "$d/coordinator") / 1000000" | bc -l)" \
    "$(echo "$(stat -c %s "$d/worker") / 1000000" | bc -l)"
done

for ((r = 1; r <= rounds; r++)); do
  for label in before after; do
    d="$before"; [ "$label" = after ] && d="$after"
    "$d/coordinator" bench-dispatch --jobs 100000 --workers 2 --slots 64 --json 2>/dev/null |
      python3 scripts/jobs_per_second.py >> "$work/dispatch-$label"
    out="$work/river-$label-$r"
    start=$(date +%s.%N)
    "$d/coordinator" submit jobs/river.toml --out "$out" --workers 2 >/dev/null 2>&1
    echo "$(date +%s.%N) - $start" | bc -l >> "$work/river-$label"
    rm -rf "$out"
  done
done

for f in "$work"/dispatch-* "$work"/river-before "$work"/river-after; do echo "$(basename "$f"): $(tr "\n" " " < "$f")"; done
echo "medians of $rounds rounds (alternating before/after):"
printf '%-7s %14s %16s\n' "" "dispatch jobs/s" "river build s"
for label in before after; do
  printf '%-7s %14.0f %16.2f\n' "$label" "$(median < "$work/dispatch-$label")" "$(median < "$work/river-$label")"
done
