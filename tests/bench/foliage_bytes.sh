#!/bin/bash
# Spec -> GLB bytes and time of every species preset with and without its leaves
# (docs/performance.md, "Foliage placement"). Run from anywhere after a build in build/.
cd "$(dirname "$0")/../../build"
for sp in quaking-aspen paper-birch red-alder sugar-maple white-oak eastern-redcedar coast-redwood white-mulberry lombardy-poplar douglas-fir; do
  POCL_CACHE_DIR=$PWD/pocl-cache ./client/cambium mesh <(echo "{\"species\":\"$sp\",\"seed\":1,\"foliage\":{\"enabled\":false}}") -o /tmp/sp0.glb > /tmp/sp0.log 2>&1
  POCL_CACHE_DIR=$PWD/pocl-cache ./client/cambium mesh <(echo "{\"species\":\"$sp\",\"seed\":1}") -o /tmp/sp1.glb > /tmp/sp1.log 2>&1
  a=$(stat -c %s /tmp/sp0.glb); b=$(stat -c %s /tmp/sp1.glb)
  ta=$(grep -o "total [0-9.]*" /tmp/sp0.log | tail -1); tb=$(grep -o "total [0-9.]*" /tmp/sp1.log | tail -1)
  echo "$sp wood $a with $b ratio $(python3 -c "print(round($b/$a,2))") leaves~$(( (b-a)/28 )) $ta / $tb"
done
