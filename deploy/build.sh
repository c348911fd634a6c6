#!/usr/bin/env bash
# Installs what is missing and builds Cambium into build/ (or $CAMBIUM_BUILD_DIR). The
# build runs `npm ci` and esbuild for the web viewer (client/web) and embeds it in cambiumd.
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
build=${CAMBIUM_BUILD_DIR:-$root/build}
"$root/deploy/install-deps.sh"
cmake -S "$root" -B "$build" -DCMAKE_BUILD_TYPE=Release >/dev/null
cmake --build "$build" -j"$(nproc)"
