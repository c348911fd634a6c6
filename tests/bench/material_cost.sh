#!/bin/bash
# Issue 25 part 5: spec -> GLB time and bytes of every species preset (seed 1, default
# settings, leaves included) plain and with "material": {"type": "bark"} (which implies
# the flow's texture coordinates), alternating runs of the CLI, medians of $1 (default 5)
# runs each; the textured time without the maps' own making (the service makes them once
# per species and age: "material: ... maps made in X ms", subtracted), and the bytes
# without the images. docs/performance.md, "Bark material". Run after a build in build/.
cd "$(dirname "$0")/../../build"
runs=${1:-5}
export POCL_CACHE_DIR=$PWD/pocl-cache
med() { python3 -c "import sys,statistics; print('%.1f' % statistics.median([float(x) for x in sys.argv[1:]]))" "$@"; }
printf "%-17s %9s %9s %6s %9s %9s %6s %8s %6s\n" species plain_ms bark_ms ratio plain_B bark_B ratio images flow_ms
for sp in quaking-aspen paper-birch red-alder sugar-maple white-oak eastern-redcedar coast-redwood white-mulberry lombardy-poplar douglas-fir; do
  tp=(); tb=(); tf=()
  for i in $(seq $runs); do
    ./client/cambium mesh <(echo "{\"species\":\"$sp\",\"seed\":1}") -o /tmp/mc0.glb > /tmp/mc0.log 2>&1
    ./client/cambium mesh <(echo "{\"species\":\"$sp\",\"seed\":1,\"material\":{\"type\":\"bark\"}}") -o /tmp/mc1.glb > /tmp/mc1.log 2>&1
    tp+=($(grep -o "total [0-9.]*" /tmp/mc0.log | tail -1 | cut -d' ' -f2))
    maps=$(grep -o "maps [a-z]* in [0-9.]*" /tmp/mc1.log | awk '{print $4}')
    t=$(grep -o "total [0-9.]*" /tmp/mc1.log | tail -1 | cut -d' ' -f2)
    tb+=($(python3 -c "print($t - ${maps:-0})"))
    tf+=($(grep -o "normals [0-9.]*" /tmp/mc1.log | tail -1 | cut -d' ' -f2))
  done
  a=$(stat -c %s /tmp/mc0.glb); img=$(grep -o "[0-9]* bytes of images" /tmp/mc1.log | cut -d' ' -f1)
  b=$(( $(stat -c %s /tmp/mc1.glb) - ${img:-0} ))
  ma=$(med "${tp[@]}"); mb=$(med "${tb[@]}")
  printf "%-17s %9s %9s %6.2f %9d %9d %6.2f %8s %6s\n" $sp $ma $mb $(python3 -c "print($mb/$ma)") $a $b $(python3 -c "print($b/$a)") "${img:-0}" $(med "${tf[@]}")
done
