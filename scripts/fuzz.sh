#!/usr/bin/env bash
# Runs every fuzz target (fuzz/, cargo-fuzz on the nightly toolchain) for
# RUNS inputs or SECONDS, whichever comes first, then minimises its corpus
# in place; prints one line per target with libFuzzer's own count.
#
#   scripts/fuzz.sh [RUNS=10000000] [SECONDS=1800] [TARGET...]
#
# Inputs are capped at MAX_LEN bytes (default 8192: a few datagrams, a
# frame, a config); without a cap libFuzzer sizes them from the largest
# seed (96 KB of packets) and runs 60x fewer inputs.
#
# A crash leaves its input in fuzz/artifacts/TARGET/; copy it into
# fuzz/corpus/TARGET/ as crash-NAME so tests/fuzz_corpus.rs replays it.
set -uo pipefail
cd "$(dirname "$0")/../fuzz"
runs=${1:-10000000}
secs=${2:-1800}
shift 2 2>/dev/null || shift $#
targets=("$@")
[ ${#targets[@]} -eq 0 ] && targets=(vlp16_position gvcp feed_line vlp16_data gvsp mpr_stream pcd thermal_frame genicam_xml config)
for t in "${targets[@]}"; do
  log=$(mktemp)
  cargo +nightly fuzz run "$t" -- -runs="$runs" -max_total_time="$secs" -max_len="${MAX_LEN:-8192}" \
    -rss_limit_mb=2048 -timeout=10 -print_final_stats=1 > "$log" 2>&1
  rc=$?
  done_line=$(grep -E '^Done [0-9]+ runs' "$log" | tail -1)
  crash=$(grep -E 'SUMMARY|panicked|deadly signal|Test unit written' "$log" | head -3 | tr '\n' ' ')
  cargo +nightly fuzz cmin "$t" > /dev/null 2>&1
  files=$(ls "corpus/$t" | wc -l)
  echo "$t: rc=$rc ${done_line:-no Done line} corpus=$files ${crash}"
  [ $rc -ne 0 ] && tail -40 "$log" > "/tmp/fuzz-$t.log"
  rm -f "$log"
done
