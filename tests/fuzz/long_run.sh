#!/usr/bin/env bash
# A long fuzzing run of one target (docs/security.md "Fuzzing"): builds the clang
# sub-build if needed, fuzzes TARGET for SECONDS with one job on a persistent working
# corpus (seeded from tests/fuzz/corpus/TARGET, kept between runs), and prints the
# executions, exec/s, coverage (cov/ft), corpus size and findings. A finding's reproducer
# goes to WORK/artifacts/; minimize it (fuzz_TARGET -minimize_crash=1 -runs=10000 FILE),
# add it to tests/fuzz/regressions/TARGET/ and fix the server code.
# usage: tests/fuzz/long_run.sh TARGET SECONDS [BUILD_DIR]   (default build/fuzz)
#        targets: spec lsystem lsystem_expr skeleton
set -euo pipefail
target=${1:?usage: long_run.sh TARGET SECONDS [BUILD_DIR]}
seconds=${2:?usage: long_run.sh TARGET SECONDS [BUILD_DIR]}
src=$(cd "$(dirname "$0")/../.." && pwd)
build=${3:-$src/build/fuzz}
if [[ ! -f $build/CMakeCache.txt ]]; then
  cmake -S "$src" -B "$build" -DCAMBIUM_FUZZ=ON -DCMAKE_BUILD_TYPE=RelWithDebInfo \
        -DCMAKE_C_COMPILER=clang -DCMAKE_CXX_COMPILER=clang++ >/dev/null
fi
cmake --build "$build" -j"${CAMBIUM_FUZZ_BUILD_JOBS:-1}" --target "fuzz_$target" >/dev/null
work=$build/long/$target
mkdir -p "$work/corpus" "$work/artifacts"
cp -n "$src/tests/fuzz/corpus/$target/"* "$work/corpus/" 2>/dev/null || true
dict=()
[[ -f $src/tests/fuzz/dict/$target.dict ]] && dict=(-dict="$src/tests/fuzz/dict/$target.dict")
export ASAN_OPTIONS=${ASAN_OPTIONS:-detect_leaks=1}
export UBSAN_OPTIONS=${UBSAN_OPTIONS:-print_stacktrace=1:halt_on_error=1}
log=$work/run-$(date -u +%Y%m%dT%H%M%SZ).log
before=$(ls "$work/corpus" | wc -l)
rc=0
"$build/tests/fuzz/fuzz_$target" -max_total_time="$seconds" -jobs=1 -workers=1 -timeout=25 -rss_limit_mb=2048 \
  -max_len="${CAMBIUM_FUZZ_MAX_LEN:-16384}" -print_final_stats=1 "${dict[@]}" \
  -artifact_prefix="$work/artifacts/" "$work/corpus" >"$log" 2>&1 || rc=$?
# -jobs=1 runs the fuzzer in a child whose output goes to fuzz-0.log in the current dir.
[[ -f fuzz-0.log ]] && { cat fuzz-0.log >>"$log"; rm -f fuzz-0.log; }
line=$(grep -aE '^#[0-9]+' "$log" | tail -1 || true)
findings=$(ls "$work/artifacts" | wc -l)
echo "target:      $target ($seconds s, exit $rc, log $log)"
echo "executions:  $(sed -n 's/^stat::number_of_executed_units: *//p' "$log" | tail -1)"
echo "exec/s:      $(sed -n 's/^stat::average_exec_per_sec: *//p' "$log" | tail -1)"
echo "coverage:    $(grep -aoE 'cov: [0-9]+ ft: [0-9]+' <<<"$line")"
echo "corpus:      $before -> $(ls "$work/corpus" | wc -l) files ($(grep -aoE 'corp: [0-9]+/[0-9a-zA-Z]+' <<<"$line"))"
echo "peak rss:    $(sed -n 's/^stat::peak_rss_mb: *//p' "$log" | tail -1) MB"
echo "findings:    $findings $(ls "$work/artifacts" | tr '\n' ' ')"
grep -aE 'ERROR|SUMMARY|INVARIANT|runtime error' "$log" | head -5 || true
((findings == 0 && rc == 0))
