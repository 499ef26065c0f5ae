#!/usr/bin/env bash
# Runs every fuzz target for SECONDS each (default 600) with libFuzzer via cargo-fuzz, starting from
# the seed files in fuzz/seeds/<target>. Needs the nightly toolchain and `cargo install cargo-fuzz`.
# Crashes land in fuzz/artifacts/<target>/; turn each into a regression test in tests/.
set -euo pipefail
cd "$(dirname "$0")"
SECONDS_EACH="${1:-600}"
for t in ply pcd xyz mesh image_folder model; do
  [ -f "fuzz_targets/$t.rs" ] || continue
  mkdir -p "corpus/$t"
  cp -n seeds/"$t"/* "corpus/$t/" 2>/dev/null || true
  # The model target also starts from the shipped model.
  [ "$t" = model ] && cp -n ../models/default.json "corpus/$t/" 2>/dev/null || true
  echo "== $t: ${SECONDS_EACH}s"
  cargo +nightly fuzz run -O "$t" "corpus/$t" -- \
    -max_total_time="$SECONDS_EACH" -rss_limit_mb=2048 -timeout=10 -max_len=65536 \
    -print_final_stats=1 2>&1 | tail -n 25
done
