#!/bin/sh
# Each libFuzzer target (fuzz/) on a million inputs from seed 1, with no time limit: outside CI,
# which runs 40,000 (scripts/ci-reliability.sh). The same build, corpus and checks as CI's fuzz
# step; the summary gives each target's executions and seconds. An input that fails is left as
# build/fuzz/<target>-crash-* (reproduce: build/fuzz/<target> FILE).
#
#   ./scripts/fuzz-long.sh                       every target, side by side
#   ./scripts/fuzz-long.sh fuzz_calibration      the named ones
#   MAGCAL_FUZZ_RUNS=5000000 ./scripts/fuzz-long.sh fuzz_csv
set -eu
cd "$(dirname "$0")/.."
if [ "$#" -gt 0 ]; then
  MAGCAL_FUZZ_TARGETS="$*"
  export MAGCAL_FUZZ_TARGETS
fi
MAGCAL_FUZZ_RUNS="${MAGCAL_FUZZ_RUNS:-1000000}" MAGCAL_FUZZ_SECONDS="${MAGCAL_FUZZ_SECONDS:-0}" \
  exec ./scripts/ci-reliability.sh fuzz
