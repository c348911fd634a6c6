#!/usr/bin/env bash
# End to end through the command-line client: the example spec meshes to a GLB that
# Khronos glTF-Validator reports with 0 errors, and to a .drc that Debian's
# draco_decoder decodes with the same triangle count; a bad spec exits 3 with a
# problem document naming the JSON pointer.
# usage: cli_e2e.sh BUILD_DIR SOURCE_DIR
set -euo pipefail
build=$1 src=$2
cli=$build/client/cambium
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT

# glTF-Validator from the npm registry, pinned by tests/e2e/package-lock.json.
tools=$build/e2e-tools
if [[ ! -d $tools/node_modules/gltf-validator ]]; then
  mkdir -p "$tools"
  cp "$src/tests/e2e/package.json" "$src/tests/e2e/package-lock.json" "$tools/"
  (cd "$tools" && npm ci --no-audit --no-fund --loglevel=error)
fi

fail() { echo "FAIL: $*" >&2; exit 1; }

for ex in two-branch sapling cone-blend; do
  "$cli" mesh "$src/proto/examples/$ex.json" -o "$work/$ex.glb" | tee "$work/$ex.glb.txt"
  "$cli" mesh "$src/proto/examples/$ex.json" -o "$work/$ex.drc" | tee "$work/$ex.drc.txt"
  tris=$(grep -oE '[0-9]+ triangles' "$work/$ex.drc.txt" | grep -oE '[0-9]+')

  NODE_PATH=$tools/node_modules node "$src/tests/encode/validate_gltf.mjs" "$work/$ex.glb" | tee "$work/$ex.validator.txt"
  grep -qE 'numErrors[^0-9]*0\b' "$work/$ex.validator.txt" || fail "$ex.glb: validator reported errors"

  draco_decoder -i "$work/$ex.drc" -o "$work/$ex.obj" >/dev/null || fail "$ex.drc: draco_decoder failed"
  faces=$(grep -c '^f ' "$work/$ex.obj")
  [[ $faces == "$tris" ]] || fail "$ex.drc: draco_decoder gave $faces faces, cambium reported $tris"
  echo "$ex: glb valid, drc decodes to $faces triangles"
done

# A preview and a volume in-process: a PNG of the asked size, a .vdb OpenVDB file.
"$cli" mesh "$src/proto/examples/preview.json" -o "$work/preview.png" | tee "$work/preview.txt"
grep -q '384x512 preview' "$work/preview.txt" || fail "preview: no 384x512 line"
[[ $(head -c 8 "$work/preview.png" | od -An -tx1 | tr -d ' \n') == 89504e470d0a1a0a ]] || fail "preview.png: not a PNG"
"$cli" mesh "$src/proto/examples/two-branch.json" -o "$work/two-branch.vdb" | tee "$work/vdb.txt"
grep -q 'bytes vdb' "$work/vdb.txt" || fail "vdb: no summary line"
echo "preview and volume written"

# A bad spec: exit status 3 and a problem document with the pointer.
echo '{"skeleton":{"internodes":[{"id":0,"parent":null,"start":[0,0,0],"end":[0,0,1],"base_radius":0.1,"tip_radius":0.1,"colour":"red"}]}}' > "$work/bad.json"
set +e
"$cli" mesh "$work/bad.json" -o "$work/bad.glb" 2> "$work/bad.err"
rc=$?
set -e
[[ $rc == 3 ]] || fail "bad spec: exit $rc, expected 3"
grep -q '"/skeleton/internodes/0/colour"' "$work/bad.err" || fail "bad spec: pointer missing: $(cat "$work/bad.err")"
[[ ! -e $work/bad.glb ]] || fail "bad spec: an output file was written"
echo "bad spec rejected with its pointer"
