#!/usr/bin/env bash
# Writes patches/zenoh-link-tls/upstream.diff: leap's patch as a unified
# diff against the published zenoh-link-tls of the same version (fetched
# into cargo's registry cache through a scratch package). Rerun it after
# editing the patch; on a zenoh bump, read PATCHED.md first.
set -euo pipefail
cd "$(dirname "$0")/.."
patched=patches/zenoh-link-tls
version=$(sed -n 's/^version = "\(.*\)"$/\1/p' "$patched/Cargo.toml" | head -1)
scratch=$(mktemp -d)
trap 'rm -rf "$scratch"' EXIT
mkdir -p "$scratch/src"
: > "$scratch/src/lib.rs"
cat > "$scratch/Cargo.toml" <<EOF
[package]
name = "published-zenoh-link-tls"
version = "0.0.0"
edition = "2021"

[dependencies]
zenoh-link-tls = "=$version"
EOF
(cd "$scratch" && cargo fetch --quiet)
published=$(ls -d "${CARGO_HOME:-$HOME/.cargo}"/registry/src/*/zenoh-link-tls-"$version" | head -1)
ln -s "$published" "$scratch/published"
ln -s "$PWD/$patched" "$scratch/patched"
# diff exits 1 when the trees differ, which they do; timestamps are dropped
# so that the file changes only with the code.
(cd "$scratch" && diff -ruN published/src patched/src || [ $? -eq 1 ]) |
    sed -E 's/^(---|\+\+\+) ([^\t]+)\t.*/\1 \2/' > "$patched/upstream.diff"
echo "$patched/upstream.diff: $(grep -c '^diff ' "$patched/upstream.diff") files differ from zenoh-link-tls $version as published"
