# Sourced by the scripts that build in the test command's target folder
# (scripts/test.sh, scripts/cargo.sh): where it is, and the lint-while-compiling
# wrapper, so that what one builds the other reuses.
#   . scripts/cargo-env.sh
. scripts/target-env.sh
export CARGO_TERM_COLOR=never
# Test binaries bake their checkout's path in (env!("CARGO_MANIFEST_DIR")), and
# cargo reuses a binary built from another clone of the same sources: when the
# shared target dir was last used by another checkout, mark our sources as
# changed so that the workspace's crates (not the dependencies) are rebuilt here.
mkdir -p "$CARGO_TARGET_DIR"
leap_checkout_mark="$CARGO_TARGET_DIR/.leap-checkout"
if [ "$(cat "$leap_checkout_mark" 2>/dev/null)" != "$PWD" ]; then
    { git ls-files -z '*.rs' 2>/dev/null || find . -name '*.rs' -not -path './target/*' -print0; } |
        xargs -0 touch
    echo "$PWD" > "$leap_checkout_mark"
fi
unset leap_checkout_mark

# Clippy's lints as the workspace's crates compile (the driver cargo clippy
# uses, as cargo's wrapper for workspace members). Cargo's fingerprints include
# the wrapper: a build without it rebuilds every workspace crate.
lint_while_compiling() {
    export RUSTC_WORKSPACE_WRAPPER="$(rustc --print sysroot)/bin/clippy-driver"
    export CLIPPY_ARGS="-D__CLIPPY_HACKERY__warnings__CLIPPY_HACKERY__"
}
