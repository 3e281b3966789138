#!/usr/bin/env bash
# Runs every fuzz target for a short time (default 60 s each; FUZZ_SECONDS to change).
# Needs the nightly toolchain and cargo-fuzz (`cargo install cargo-fuzz`). Crash inputs land
# in fuzz/artifacts/TARGET/; copy each into crates/blobby/tests/data/fuzz/TARGET/ so that the
# regression test `fuzz_regressions` replays it.
set -euo pipefail
cd "$(dirname "$0")"
secs=${FUZZ_SECONDS:-60}
for t in volume_streams volume_files mesh_files scene; do
  echo "== $t ($secs s)"
  cargo +nightly fuzz run "$t" -- -max_total_time="$secs" -rss_limit_mb=2048 -max_len=65536
done
