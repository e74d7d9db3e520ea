#!/usr/bin/env bash
# Users' own objects against the primitives, side by side in one run: River
# with one token replaced by a YCB object (assets/ycb/), each in turn, and
# with all four (jobs/river-ycb.toml), against primitive River. CPU time of
# the whole `coordinator submit` (its two local workers included) per demo,
# and the demos that failed, over every transition x LEAP_BENCH_SEEDS
# (default 2) seeds. ROUNDS rounds (default 3) one scene after another; each
# scene's figure is its fastest round, its ratio against primitive River's.
# A warm-up build first fills the decomposition cache (the power drill's),
# as any build after a user's first does. A second table gives CLIPort's
# tasks (jobs/put-block-in-bowl.toml and the others, on Ravens' assets)
# beside the primitive tasks, CPU per demo at LEAP_BENCH_TASK_SEEDS (default
# 10) demos per transition.
# Usage: scripts/bench-objects.sh [ROUNDS]   (LEAP_BIN_DIR: the binaries,
# default the test command's; docs/BENCHMARKS.md keeps the figures)
set -euo pipefail
cd "$(dirname "$0")/.."
. scripts/target-env.sh
bin="${LEAP_BIN_DIR:-$CARGO_TARGET_DIR/debug}"
seeds="${LEAP_BENCH_SEEDS:-2}"
rounds="${1:-3}"
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
export LEAP_CACHE_DIR="$work/cache"

# name, job file, then --set flags.
scenes=(
    "primitive River|jobs/river.toml"
    "banana (its 6 given hulls, textured)|jobs/river.toml|scene.entities.human.asset=\"ycb/banana.urdf\"|scene.entities.human.collision={ max_hulls = 6 }"
    "foam brick (15,728-face hull)|jobs/river.toml|scene.entities.sheep.asset=\"ycb/foam_brick.urdf\"|scene.entities.sheep.collision={ shape = \"hull\" }"
    "scissors (14 given hulls merged to 4, frame off its body)|jobs/river.toml|scene.entities.wolf.asset=\"ycb/scissors.urdf\""
    "power drill (decomposed by leap into 4)|jobs/river.toml|scene.entities.grass.asset=\"ycb/power_drill.urdf\""
    "all four (jobs/river-ycb.toml)|jobs/river-ycb.toml"
)
tasks=(river hanoi blocks sort hanoi-ravens put-block-in-bowl stack-block-pyramid-seq packing-shapes assembling-kits-seq)
task_seeds="${LEAP_BENCH_TASK_SEEDS:-10}"

build() {
    local job="$1" out="$2" stats="$3"
    shift 3
    local sets=(--set "dataset.demos_per_transition=$seeds")
    for s in "$@"; do sets+=(--set "$s"); done
    /usr/bin/time -f "%U %S" -o "$stats.time" \
        "$bin/coordinator" submit "$job" --out "$out" --json \
        "${sets[@]}" > "$stats.json" 2> "$stats.log" ||
        { cat "$stats.log" >&2; exit 1; }
    rm -rf "$out"
}

build jobs/river-ycb.toml "$work/warm" "$work/warm" dataset.demos_per_transition=1
for round in $(seq "$rounds"); do
    for i in "${!scenes[@]}"; do
        IFS='|' read -r -a fields <<< "${scenes[$i]}"
        build "${fields[1]}" "$work/out" "$work/$i.$round" "${fields[@]:2}"
    done
    for t in "${tasks[@]}"; do
        build "jobs/$t.toml" "$work/out" "$work/task-$t.$round" "dataset.demos_per_transition=$task_seeds"
    done
done

python3 - "$work" "$rounds" "$seeds" "$bin" "$task_seeds" "${tasks[*]}" "${scenes[@]}" <<'EOF'
import json, subprocess, sys
work, rounds, seeds, binaries = sys.argv[1], int(sys.argv[2]), sys.argv[3], sys.argv[4]
task_seeds, tasks = sys.argv[5], sys.argv[6].split()
names = [s.split("|")[0] for s in sys.argv[7:]]
def cpu(i, r):
    user, system = open(f"{work}/{i}.{r}.time").read().split()[-2:]
    return float(user) + float(system)
cores = subprocess.run(["nproc"], capture_output=True, text=True).stdout.strip()
date = subprocess.run(["date", "-u", "+%F"], capture_output=True, text=True).stdout.strip()
print(f"{date}, {cores} cores, binaries in {binaries}, {seeds} demos per transition, fastest of {rounds} rounds")
print(f"| scene | demos | failed | CPU s | CPU ms/demo | vs primitive River |")
print(f"|---|---|---|---|---|---|")
base = None
for i, name in enumerate(names):
    best = min(range(1, rounds + 1), key=lambda r: cpu(i, r))
    summary = json.load(open(f"{work}/{i}.{best}.json"))
    seconds = cpu(i, best)
    base = base or seconds
    demos = summary["demos"]
    print(f"| {name} | {demos} | {summary['failed']} | {seconds:.2f} | {1000 * seconds / demos:.1f} | {seconds / base:.2f}x |")
print()
print(f"{task_seeds} demos per transition, fastest of {rounds} rounds")
print("| task | demos | failed | CPU s | CPU ms/demo |")
print("|---|---|---|---|---|")
for t in tasks:
    best = min(range(1, rounds + 1), key=lambda r: cpu(f"task-{t}", r))
    summary = json.load(open(f"{work}/task-{t}.{best}.json"))
    seconds = cpu(f"task-{t}", best)
    print(f"| {t} | {summary['demos']} | {summary['failed']} | {seconds:.2f} | {1000 * seconds / summary['demos']:.1f} |")
EOF
