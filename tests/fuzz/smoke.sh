#!/usr/bin/env bash
# CI fuzz smoke (CTest fuzz_smoke): configures and builds the clang sub-build of the
# fuzz targets (-DCAMBIUM_FUZZ=ON: ASan + UBSan + libFuzzer) in BUILD_DIR, replays every
# target's seed corpus and regressions through the sanitized binary, then fuzzes each
# target for CAMBIUM_FUZZ_SECONDS (default 10) on a copy of its corpus. Fails on any
# finding: a crash, a sanitizer report, a broken invariant, a hang (-timeout) or a
# memory blow-up (-rss_limit_mb); the reproducer is kept under BUILD_DIR/smoke/.
# usage: tests/fuzz/smoke.sh SOURCE_DIR BUILD_DIR
set -euo pipefail
src=$(cd "${1:?usage: smoke.sh SOURCE_DIR BUILD_DIR}" && pwd)
build=${2:?usage: smoke.sh SOURCE_DIR BUILD_DIR}
seconds=${CAMBIUM_FUZZ_SECONDS:-10}
jobs=${CAMBIUM_FUZZ_BUILD_JOBS:-2}
targets=(spec lsystem lsystem_expr skeleton)
t0=$SECONDS

for tool in clang clang++ llvm-symbolizer; do
  command -v "$tool" >/dev/null || { echo "fuzz smoke: $tool not found (deploy/install-deps.sh installs it)" >&2; exit 1; }
done
if [[ ! -f $build/CMakeCache.txt ]]; then
  cmake -S "$src" -B "$build" -DCAMBIUM_FUZZ=ON -DCMAKE_BUILD_TYPE=RelWithDebInfo \
        -DCMAKE_C_COMPILER=clang -DCMAKE_CXX_COMPILER=clang++ >/dev/null
fi
cmake --build "$build" -j"$jobs" >/dev/null
echo "fuzz smoke: sub-build ready after $((SECONDS - t0)) s"

export ASAN_OPTIONS=${ASAN_OPTIONS:-abort_on_error=0:detect_leaks=1}
export UBSAN_OPTIONS=${UBSAN_OPTIONS:-print_stacktrace=1:halt_on_error=1}
work=$build/smoke
rm -rf "$work"
mkdir -p "$work"
status=0
for t in "${targets[@]}"; do
  bin=$build/tests/fuzz/fuzz_$t
  dict=()
  [[ -f $src/tests/fuzz/dict/$t.dict ]] && dict=(-dict="$src/tests/fuzz/dict/$t.dict")
  mkdir -p "$work/$t/corpus" "$work/$t/artifacts"
  cp "$src/tests/fuzz/corpus/$t/"* "$work/$t/corpus/"
  replay=("$src/tests/fuzz/corpus/$t")
  [[ -d $src/tests/fuzz/regressions/$t ]] && replay+=("$src/tests/fuzz/regressions/$t")
  # The sanitized replay of the seeds and every past finding.
  if ! "$bin" -runs=0 -timeout=25 -rss_limit_mb=2048 -max_len=1048576 "${replay[@]}" >"$work/$t/replay.log" 2>&1; then
    echo "fuzz smoke: $t: replay of corpus/regressions FAILED" >&2
    tail -40 "$work/$t/replay.log" >&2
    status=1
    continue
  fi
  rc=0
  "$bin" -max_total_time="$seconds" -timeout=25 -rss_limit_mb=2048 -print_final_stats=1 "${dict[@]}" \
         -artifact_prefix="$work/$t/artifacts/" "$work/$t/corpus" >"$work/$t/fuzz.log" 2>&1 || rc=$?
  execs=$(sed -n 's/^stat::number_of_executed_units: *//p' "$work/$t/fuzz.log")
  line=$(grep -E '^#[0-9]+' "$work/$t/fuzz.log" | tail -1 || true)
  if ((rc != 0)) || compgen -G "$work/$t/artifacts/*" >/dev/null; then
    echo "fuzz smoke: $t: FINDING (exit $rc); reproducer in $work/$t/artifacts/" >&2
    grep -E 'ERROR|SUMMARY|INVARIANT|runtime error|Test unit written' "$work/$t/fuzz.log" | head -20 >&2 || true
    tail -30 "$work/$t/fuzz.log" >&2
    status=1
  else
    echo "fuzz smoke: $t: ${seconds} s, ${execs:-?} executions, no finding  [$line]"
  fi
done
echo "fuzz smoke: total $((SECONDS - t0)) s"
exit $status
