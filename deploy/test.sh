#!/usr/bin/env bash
# Quick start, tests: install what is missing, build, and run the whole test suite
# (unit, device-vs-host, mesh validity, round trips, end to end). CI runs exactly this.
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
build=${CAMBIUM_BUILD_DIR:-$root/build}
"$root/deploy/build.sh"
export POCL_CACHE_DIR=${POCL_CACHE_DIR:-$build/pocl-cache}
# Khronos glTF-Validator (GLB checks) and playwright-core (the web viewer in chromium),
# from npm, pinned by tests/e2e/package-lock.json; reinstalled when the lock changes.
tools=$build/e2e-tools
if [[ ! -d $tools/node_modules ]] || ! cmp -s "$root/tests/e2e/package-lock.json" "$tools/package-lock.json"; then
  mkdir -p "$tools"
  cp "$root/tests/e2e/package.json" "$root/tests/e2e/package-lock.json" "$tools/"
  (cd "$tools" && npm ci --no-audit --no-fund --loglevel=error)
fi
export NODE_PATH=$tools/node_modules
cd "$build"
ctest --output-on-failure -j"$(nproc)" --timeout 900 "$@"
