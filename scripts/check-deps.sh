#!/usr/bin/env bash
# Checks the crate dependency rules of ARCHITECTURE.md with cargo tree:
# common links no other leap crate and none of zenoh, rapier3d, tch; scene and sim
# link no zenoh, parquet, arrow or tch (scene no rapier3d either); dataset and the
# protocol no rapier3d; the coordinator neither the simulator nor rapier3d (its
# workers are processes); nothing but the trainer links tch (and the trainer
# neither the coordinator, the worker nor zenoh).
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
forbid leap-common leap-scene leap-sim leap-dataset leap-protocol leap-worker leap-coordinator zenoh rapier3d tch
forbid leap-scene leap-sim leap-dataset leap-protocol leap-worker leap-coordinator zenoh rapier3d parquet arrow-array tch
forbid leap-sim leap-dataset leap-protocol leap-worker leap-coordinator zenoh parquet arrow-array tch
forbid leap-dataset leap-scene leap-sim leap-protocol leap-worker leap-coordinator rapier3d zenoh tch
forbid leap-protocol leap-scene leap-sim leap-worker leap-coordinator rapier3d tch
forbid leap-worker leap-coordinator leap-trainer tch torch-sys
forbid leap-coordinator leap-sim leap-worker leap-trainer rapier3d tch torch-sys
forbid leap-trainer leap-coordinator leap-worker zenoh
[ "$fail" = 0 ] && echo "dependency rules hold"
exit "$fail"
