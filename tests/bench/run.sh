#!/usr/bin/env bash
# Builds the benchmark and the OpenVDB baseline peer, then runs them in one session.
# usage: tests/bench/run.sh [bench_core args...]
set -euo pipefail
root=$(cd "$(dirname "$0")/../.." && pwd)
build=${CAMBIUM_BUILD_DIR:-$root/build}
peers=${CAMBIUM_PEERS_DIR:-$root/../shared/bench/peers}
"$root/deploy/install-deps.sh"
cmake -S "$root" -B "$build" -DCMAKE_BUILD_TYPE=Release >/dev/null
cmake --build "$build" --target bench_core -j"$(nproc)"
if [[ -d "$peers/openvdb_tree" ]]; then
  cmake -S "$peers/openvdb_tree" -B "$build/peer" >/dev/null
  cmake --build "$build/peer" -j"$(nproc)"
fi
export POCL_CACHE_DIR=${POCL_CACHE_DIR:-$build/pocl-cache}
exec "$build/tests/bench/bench_core" --gen "$root/../shared/bench/gen_tree.py" --peer "$build/peer/openvdb_tree" "$@"
