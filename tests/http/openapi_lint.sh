#!/usr/bin/env bash
# Lints proto/openapi.json (and the spec schema it references) with Redocly CLI's recommended rules, as
# errors: the test fails on any problem, warnings included (recommended-strict is recommended with every
# warning made an error; a warning that still gets through fails the test too). Redocly comes from the npm
# registry, pinned by tests/http/package-lock.json, installed once into the build folder.
# usage: openapi_lint.sh BUILD_DIR SOURCE_DIR [OPENAPI_FILE]   (the file defaults to SOURCE_DIR/proto/openapi.json)
set -euo pipefail
build=$1 src=$2 doc=${3:-$2/proto/openapi.json}
tools=$build/http-tools
if [[ ! -x $tools/node_modules/.bin/redocly ]] || ! cmp -s "$src/tests/http/package-lock.json" "$tools/package-lock.json"; then
  mkdir -p "$tools"
  cp "$src/tests/http/package.json" "$src/tests/http/package-lock.json" "$tools/"
  (cd "$tools" && npm ci --no-audit --no-fund --loglevel=error)
fi
# No telemetry or update checks from a test.
export REDOCLY_TELEMETRY=off REDOCLY_SUPPRESS_UPDATE_NOTICE=true
status=0
out=$("$tools/node_modules/.bin/redocly" lint --extends=recommended-strict --format=stylish "$doc" 2>&1) || status=$?
printf '%s\n' "$out"
if (( status != 0 )); then
  echo "openapi_lint: redocly lint failed (exit $status)" >&2
  exit 1
fi
if grep -Eq '^[[:space:]]*[0-9]+:[0-9]+[[:space:]]+(warning|error)[[:space:]]|You have [0-9]+ warning' <<<"$out"; then
  echo "openapi_lint: redocly reported problems; proto/openapi.json must lint clean" >&2
  exit 1
fi
