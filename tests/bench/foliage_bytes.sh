#!/bin/bash
# Spec -> GLB bytes and time of every species preset with and without its leaves, for the
# Draco (default) and the meshopt .glb, as files and as the gzip copy the service sends a
# client that accepts gzip (docs/performance.md, "Foliage placement"). Run from anywhere
# after a build in build/. Times are the CLI's "total" (one run each; the machine is shared).
cd "$(dirname "$0")/../../build"
gz() { gzip -6 -c "$1" | wc -c; }
printf "%-17s %-7s %8s %8s %6s %8s %8s %6s %7s %s\n" species codec wood leafy ratio wood.gz leafy.gz ratio leaves "ms wood/leafy"
for sp in quaking-aspen paper-birch red-alder sugar-maple white-oak eastern-redcedar coast-redwood white-mulberry lombardy-poplar douglas-fir; do
  for c in draco meshopt; do
    POCL_CACHE_DIR=$PWD/pocl-cache ./client/cambium mesh <(echo "{\"species\":\"$sp\",\"seed\":1,\"compression\":\"$c\",\"foliage\":{\"enabled\":false}}") -o /tmp/sp0.glb > /tmp/sp0.log 2>&1
    POCL_CACHE_DIR=$PWD/pocl-cache ./client/cambium mesh <(echo "{\"species\":\"$sp\",\"seed\":1,\"compression\":\"$c\"}") -o /tmp/sp1.glb > /tmp/sp1.log 2>&1
    a=$(stat -c %s /tmp/sp0.glb); b=$(stat -c %s /tmp/sp1.glb); ga=$(gz /tmp/sp0.glb); gb=$(gz /tmp/sp1.glb)
    ta=$(grep -o "total [0-9.]*" /tmp/sp0.log | tail -1 | cut -d' ' -f2); tb=$(grep -o "total [0-9.]*" /tmp/sp1.log | tail -1 | cut -d' ' -f2)
    n=$(grep -o "foliage: [0-9]*" /tmp/sp1.log | cut -d' ' -f2)
    printf "%-17s %-7s %8d %8d %6.2f %8d %8d %6.2f %7s %s / %s\n" $sp $c $a $b $(python3 -c "print($b/$a)") $ga $gb $(python3 -c "print($gb/$ga)") "${n:-0}" $ta $tb
  done
done
