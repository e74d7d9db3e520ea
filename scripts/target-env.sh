# Sourced by every script that builds or runs leap's binaries: the target
# folder, outside the clone so that CI and fresh clones reuse builds, set here
# once; and the release build of the two binaries.
#   . scripts/target-env.sh
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/leap/target}"

# The release `coordinator` and `worker` into $CARGO_TARGET_DIR/release
# (further cargo flags pass through, e.g. --quiet).
build_release() {
    cargo build --release "$@" --bin coordinator --bin worker
}
