#!/usr/bin/env bash
# The long coverage-guided run (fuzz/README.md): every target in turn, each
# for SECONDS (default 620) of afl-fuzz at nice 19, seeded from
# fuzz/corpus/<target>, findings in fuzz/out/<target> (ignored by git).
# Needs `cargo install cargo-afl` and, in fuzz/, `cargo afl build --release`.
#   fuzz/long_run.sh [SECONDS] [TARGET...]
set -euo pipefail
cd "$(dirname "$0")"
seconds=${1:-620}
shift || true
targets=("$@")
[[ ${#targets[@]} -gt 0 ]] || targets=(job veg bou msh tetgen query)
export AFL_SKIP_CPUFREQ=1 AFL_I_DONT_CARE_ABOUT_MISSING_CRASHES=1 AFL_NO_UI=1 AFL_NO_AFFINITY=1
for t in "${targets[@]}"; do
  rm -rf "out/$t" && mkdir -p out
  start=$(date +%s)
  # -t 500: a single input over 500 ms is a hang; -m 1024: over 1 GiB of
  # address space is an out-of-memory crash; -V: stop after $seconds
  nice -n 19 cargo afl fuzz -i "corpus/$t" -o "out/$t" -t 500 -m 1024 -V "$seconds" \
    target/release/fuzz "$t" >"out/$t.log" 2>&1 || echo "$t: afl-fuzz exited $?"
  echo "$t: $(($(date +%s) - start)) s wall"
  grep -E '^(run_time|execs_done|execs_per_sec|corpus_count|bitmap_cvg|edges_found|total_edges|saved_crashes|saved_hangs|peak_rss_mb) ' \
    "out/$t/default/fuzzer_stats" | tr -s ' ' | paste -sd' '
done
