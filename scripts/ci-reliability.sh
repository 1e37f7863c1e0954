#!/bin/sh
# magcal's reliability steps (issue 5), called at the end of .ci/run after the test workflow:
#   1. fuzz      build the libFuzzer targets (clang) and run each on MAGCAL_FUZZ_RUNS inputs
#                (default 40000, seed 1) on a copy of the committed seed corpus (fuzz/corpus/<target>/);
#                MAGCAL_FUZZ_TARGETS names a subset (scripts/fuzz-long.sh: a million inputs each)
#   2. sanitize  the whole test suite under ASan + UBSan (cmake --workflow --preset sanitize),
#                -O1 -g1; nearly all of it is the build (the tests run in seconds)
#   3. cross     the core tests cross-built for aarch64 and armhf, run under qemu-user
#                (cmake --workflow --preset cross-aarch64 / cross-armhf)
#   4. baremetal the float streaming path of every model compiled and linked for a Cortex-M4F
#                (scripts/baremetal.sh: no printf, no double helpers, no heap; flash and RAM)
#   What each step costs (CPU seconds per translation unit, before and after the explicit
#   instantiations of instances/) and the whole of .ci/run against CI's 90 minutes: the table at
#   the end of docs/reliability.md.
# Every step prints its wall time; a summary with the fuzz executions per target ends the run.
#
#   ./scripts/ci-reliability.sh                 all four (what .ci/run calls)
#   MAGCAL_CI_SANITIZE=0 MAGCAL_CI_CROSS=0 MAGCAL_CI_BAREMETAL=0 ./scripts/ci-reliability.sh
#                                               fuzz only (quick, local)
#   ./scripts/ci-reliability.sh cross           only the named steps
#   MAGCAL_FUZZ_RUNS=-1 MAGCAL_FUZZ_SECONDS=600 ./scripts/ci-reliability.sh fuzz   (explore)
set -eu
cd "$(dirname "$0")/.."

default_steps="fuzz"
if [ "${MAGCAL_CI_SANITIZE:-1}" != 0 ]; then default_steps="$default_steps sanitize"; fi
if [ "${MAGCAL_CI_CROSS:-1}" != 0 ]; then default_steps="$default_steps cross"; fi
if [ "${MAGCAL_CI_BAREMETAL:-1}" != 0 ]; then default_steps="$default_steps baremetal"; fi
steps="${*:-$default_steps}"
fuzz_seconds="${MAGCAL_FUZZ_SECONDS:-300}"
# CI runs a fixed number of inputs from a fixed seed, so that a run is reproducible and a green
# run here is a green run there (a time limit would explore further on a faster machine).
# MAGCAL_FUZZ_RUNS=-1 fuzzes until MAGCAL_FUZZ_SECONDS instead (0: no time limit).
fuzz_runs="${MAGCAL_FUZZ_RUNS:-40000}"
summary=""

now() { date +%s; }
note() { summary="$summary$1
"; }

fuzz_one() {
  t="$1"
  started=$(now)
  work="build/fuzz/work/$t"
  rm -rf "$work" && mkdir -p "$work"
  # New inputs go to the work directory; the committed corpus is only read.
  if "build/fuzz/$t" -runs="$fuzz_runs" -max_total_time="$fuzz_seconds" -seed=1 -print_final_stats=1 -timeout=10 \
      -rss_limit_mb=2048 -artifact_prefix="build/fuzz/$t-" "$work" "fuzz/corpus/$t" \
      >"build/fuzz/$t.log" 2>&1; then
    echo ok >"build/fuzz/$t.status"
  else
    echo failed >"build/fuzz/$t.status"
  fi
  echo $(( $(now) - started )) >"build/fuzz/$t.seconds"
}

step_fuzz() {
  # -O1 -g1, as the sanitize preset: the instrumented targets build faster than at -O2 -g, and
  # the run is a fixed number of inputs.
  cmake -S fuzz -B build/fuzz -G Ninja -DCMAKE_CXX_COMPILER=clang++ -DCMAKE_BUILD_TYPE=RelWithDebInfo \
    "-DCMAKE_CXX_FLAGS_RELWITHDEBINFO=-O1 -g1 -DNDEBUG"
  targets="${MAGCAL_FUZZ_TARGETS:-fuzz_csv fuzz_calibration fuzz_two_step fuzz_accumulator fuzz_ekf fuzz_ulog fuzz_dataflash}"
  # shellcheck disable=SC2086  # the target names are words
  cmake --build build/fuzz -j2 --target $targets
  # The targets run side by side (each is one process, one thread; a fixed seed and run count,
  # so the same inputs as one after another), then report in a fixed order.
  pids=""
  for t in $targets; do
    rm -f "build/fuzz/$t.status"
    fuzz_one "$t" &
    pids="$pids $!"
  done
  for p in $pids; do wait "$p" || true; done
  failed=0
  for t in $targets; do
    if [ "$(cat "build/fuzz/$t.status" 2>/dev/null)" != ok ]; then
      tail -n 60 "build/fuzz/$t.log"
      echo "ci-reliability: $t found a failure (reproducer: build/fuzz/$t-*)" >&2
      failed=1
      continue
    fi
    execs=$(sed -n 's/^stat::number_of_executed_units: *//p' "build/fuzz/$t.log")
    corpus=$(ls "build/fuzz/work/$t" | wc -l)
    note "  $t: ${execs:-?} executions (seed 1) in $(cat "build/fuzz/$t.seconds") s, no failure ($corpus new corpus entries)"
  done
  return "$failed"
}

step_sanitize() {
  cmake --workflow --preset sanitize
}

step_cross() {
  cmake --workflow --preset cross-aarch64
  cmake --workflow --preset cross-armhf
}

for s in $steps; do
  start=$(now)
  echo "== ci-reliability: $s"
  case "$s" in
    fuzz) step_fuzz ;;
    sanitize) step_sanitize ;;
    cross) step_cross ;;
    baremetal) ./scripts/baremetal.sh build/baremetal ;;
    *) echo "ci-reliability: unknown step '$s' (fuzz, sanitize, cross, baremetal)" >&2; exit 2 ;;
  esac
  note "$s: $(( $(now) - start )) s"
done
echo "== ci-reliability: summary"
printf '%s' "$summary"
