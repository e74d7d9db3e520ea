#!/usr/bin/env bash
# Checks the crate dependency rules of ARCHITECTURE.md with cargo tree:
# common links no other leap crate and none of zenoh, rapier3d, tch; sim links no
# zenoh, parquet, arrow or tch; dataset no rapier3d; nothing but a trainer links tch.
set -euo pipefail
cd "$(dirname "$0")/.."
fail=0
deps() { cargo tree --quiet -p "$1" --edges normal --prefix none --format '{p}' | awk '{print $1}' | sort -u; }
forbid() {
  local crate=$1; shift
  local all; all=$(deps "$crate")
  for bad in "$@"; do
    if grep -qx "$bad" <<<"$all"; then
      echo "dependency rule broken: $crate depends on $bad" >&2
      fail=1
    fi
  done
}
forbid leap-common leap-sim leap-dataset leap-worker leap-coordinator zenoh rapier3d tch
forbid leap-sim leap-dataset leap-worker leap-coordinator zenoh parquet arrow-array tch
forbid leap-dataset leap-sim leap-worker leap-coordinator rapier3d zenoh tch
forbid leap-worker leap-coordinator tch
forbid leap-coordinator tch
[ "$fail" = 0 ] && echo "dependency rules hold"
exit "$fail"
