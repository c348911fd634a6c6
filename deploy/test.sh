#!/usr/bin/env bash
# Quick start, tests: install what is missing, build, and run the whole test suite
# (unit, device-vs-host, mesh validity, round trips, end to end). CI runs exactly this.
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
build=${CAMBIUM_BUILD_DIR:-$root/build}
"$root/deploy/build.sh"
export POCL_CACHE_DIR=${POCL_CACHE_DIR:-$build/pocl-cache}
cd "$build"
ctest --output-on-failure -j"$(nproc)" --timeout 900 "$@"
