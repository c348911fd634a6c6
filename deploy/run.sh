#!/usr/bin/env bash
# Quick start, main job: install what is missing, build, and mesh the example tree into
# a GLB (build/two-branch.glb). Pass another spec and output to mesh those instead:
#   deploy/run.sh [SPEC.json [OUT.glb|OUT.drc]]
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
build=${CAMBIUM_BUILD_DIR:-$root/build}
"$root/deploy/build.sh"
spec=${1:-$root/proto/examples/two-branch.json}
out=${2:-$build/two-branch.glb}
exec "$build/client/cambium" mesh "$spec" -o "$out"
