#!/usr/bin/env bash
# Runs every fuzz target for a short time (default 60 s each; FUZZ_SECONDS to change).
# Needs the nightly toolchain and cargo-fuzz (`cargo install cargo-fuzz`). Crash inputs land
# in fuzz/artifacts/TARGET/; copy each into crates/blobby/tests/data/fuzz/TARGET/ so that the
# regression test `fuzz_regressions` replays it.
set -euo pipefail
cd "$(dirname "$0")"
secs=${FUZZ_SECONDS:-60}
hostile=../crates/blobby/tests/data/hostile
# Seeds: the hostile-input corpus (issue 21) by kind, small enough for -max_len.
seed_into() {
  local t=$1
  shift
  mkdir -p "corpus/$t"
  for f in "$@"; do
    if [ -f "$f" ] && [ "$(wc -c <"$f")" -le 65536 ]; then cp "$f" "corpus/$t/"; fi
  done
}
seed_into volume_streams "$hostile"/*.nrrd "$hostile"/*.nii "$hostile"/*.nhdr
seed_into volume_files "$hostile"/*.nrrd "$hostile"/*.nii "$hostile"/*.nhdr
seed_into mesh_files "$hostile"/*.glb "$hostile"/*.stl "$hostile"/*.ply
seed_into scene "$hostile"/*.toml
# Memory: libFuzzer's RSS limit, and inside each target blobby's own budget of 1 GiB.
for t in volume_streams volume_files mesh_files scene; do
  echo "== $t ($secs s)"
  cargo +nightly fuzz run "$t" "corpus/$t" -- -max_total_time="$secs" -rss_limit_mb=2048 \
    -malloc_limit_mb=1536 -max_len=65536
done
