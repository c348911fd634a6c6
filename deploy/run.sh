#!/usr/bin/env bash
# Quick start, main job: install what is missing, build, and run the service cambiumd on
# its embedded defaults (127.0.0.1:8080, disk cache under ~/.cache/cambium/assets plus an
# in-memory LRU, PoCL CPU). Arguments go to cambiumd (see docs/http.md), e.g.
#   deploy/run.sh --listen 0.0.0.0:9000 --cache-dir /var/cache/cambium
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
build=${CAMBIUM_BUILD_DIR:-$root/build}
"$root/deploy/build.sh"
exec "$build/server/cambiumd/cambiumd" "$@"
