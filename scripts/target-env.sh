# Sourced by every script that builds or runs leap's binaries: the target
# folder, outside the clone so that CI and fresh clones reuse builds, set here
# once; and the release build of the two binaries.
#   . scripts/target-env.sh
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/leap/target}"

# OpenH264 (the trajectory videos' encoder, built from source) assembles its
# SIMD kernels when nasm is installed: a frame encodes in a third of the time
# of its C, to the same bytes (docs/BENCHMARKS.md). Debian's package, installed
# here before a build on a machine without it; a build without it still works.
ensure_nasm() {
    command -v nasm >/dev/null && return
    echo "installing nasm (OpenH264's assembly), Debian's package" >&2
    if ! { apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq nasm; } > /dev/null 2>&1; then
        echo "warning: cannot install nasm: OpenH264 builds without its assembly (the same videos, encoded about 2.5 times slower)" >&2
    fi
}

# The release `coordinator` and `worker` into $CARGO_TARGET_DIR/release
# (further cargo flags pass through, e.g. --quiet).
build_release() {
    ensure_nasm
    cargo build --release "$@" --bin coordinator --bin worker
}
