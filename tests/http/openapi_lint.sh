#!/usr/bin/env bash
# Lints proto/openapi.json with Redocly CLI (its recommended rules): the test fails on any
# error; warnings are printed. Redocly comes from the npm registry, pinned by
# tests/http/package-lock.json, installed once into the build folder.
# usage: openapi_lint.sh BUILD_DIR SOURCE_DIR
set -euo pipefail
build=$1 src=$2
tools=$build/http-tools
if [[ ! -x $tools/node_modules/.bin/redocly ]] || ! cmp -s "$src/tests/http/package-lock.json" "$tools/package-lock.json"; then
  mkdir -p "$tools"
  cp "$src/tests/http/package.json" "$src/tests/http/package-lock.json" "$tools/"
  (cd "$tools" && npm ci --no-audit --no-fund --loglevel=error)
fi
# No telemetry or update checks from a test.
export REDOCLY_TELEMETRY=off REDOCLY_SUPPRESS_UPDATE_NOTICE=true
"$tools/node_modules/.bin/redocly" lint --format=stylish "$src/proto/openapi.json"
