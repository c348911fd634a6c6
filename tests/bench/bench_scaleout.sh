#!/usr/bin/env bash
# Scale-out benchmark (issue 11): throughput of cold meshes through nginx with 1, 2 and 3
# cambiumd replicas sharing one redis-server, and the cost of a Redis-tier hit against a
# local (memory) hit on a fresh replica. Everything runs on this machine (loopback).
# usage: tests/bench/bench_scaleout.sh [BUILD_DIR]   env: TREES (24), N_INTERNODES (100),
#        VOXEL (0.01), REPLICAS ("1 2 3")
set -euo pipefail
src=$(cd "$(dirname "$0")/../.." && pwd)
build=$(cd "${1:-$src/build}" && pwd)
trees=${TREES:-24} n=${N_INTERNODES:-100} voxel=${VOXEL:-0.01} replicas=${REPLICAS:-"1 2 3"}
work=$(mktemp -d)
pids=()
cleanup() {
  for p in "${pids[@]}"; do kill -9 "$p" 2>/dev/null || true; done
  wait 2>/dev/null || true
  rm -rf "$work"
}
trap cleanup EXIT
export POCL_CACHE_DIR=${POCL_CACHE_DIR:-$build/pocl-cache}
free_port() { python3 -c 'import socket;s=socket.socket();s.bind(("127.0.0.1",0));print(s.getsockname()[1])'; }
now() { date +%s.%N; }

# Specs: gen_tree.py trees, seeds 1..trees.
mkdir -p "$work/specs"
for i in $(seq 1 "$trees"); do
  python3 "$src/../shared/bench/gen_tree.py" "$n" --seed "$i" |
    python3 -c "import json,sys; print(json.dumps({'skeleton': json.load(sys.stdin), 'mesh': {'voxel_size': $voxel}}))" \
      > "$work/specs/$i.json"
done

rport=$(free_port)
redis-server --port "$rport" --bind 127.0.0.1 --save '' --appendonly no --maxmemory 1gb \
  --maxmemory-policy allkeys-lru --dir "$work" > "$work/redis.log" 2>&1 &
pids+=($!)
until redis-cli -p "$rport" ping > /dev/null 2>&1; do sleep 0.1; done

# start_replica NAME -> prints its port
start_replica() {
  local name=$1 out=$work/$1.out
  "$build/server/cambiumd/cambiumd" --listen 127.0.0.1:0 --cache-dir "$work/cache-$name" \
    --redis "redis://127.0.0.1:$rport" --replica "$name" > "$out" 2> "$work/$name.log" &
  pids+=($!)
  until grep -q 'listening on' "$out" 2>/dev/null; do sleep 0.05; done
  local port
  port=$(sed -n 's|.*listening on http://127.0.0.1:\([0-9]*\).*|\1|p' "$out")
  until curl -sf "http://127.0.0.1:$port/readyz" > /dev/null; do sleep 0.1; done
  echo "$port"
}

echo "cold meshes: $trees distinct gen_tree $n trees at voxel $voxel, through nginx; $(nproc) cores"
for r in $replicas; do
  redis-cli -p "$rport" flushall > /dev/null
  ports=()
  for k in $(seq 1 "$r"); do ports+=("$(start_replica "r$r-$k")"); done
  ng=$work/nginx-$r
  mkdir -p "$ng/logs"
  {
    echo "upstream cambium {"; echo "    least_conn;"
    for p in "${ports[@]}"; do echo "    server 127.0.0.1:$p;"; done
    echo "    keepalive 16;"; echo "}"
  } > "$ng/upstream.conf"
  nport=$(free_port)
  sed "s|listen 8080;|listen 127.0.0.1:$nport;|" "$src/deploy/nginx/cambium.conf" |
    sed 's|rate=10r/s|rate=1000r/s|' > "$ng/site.conf"   # the benchmark is one client
  cat > "$ng/nginx.conf" <<CONF
daemon off;
worker_processes 1;
pid $ng/nginx.pid;
error_log $ng/logs/error.log;
events { worker_connections 512; }
http {
  access_log off;
  client_body_temp_path $ng/body; proxy_temp_path $ng/proxy; fastcgi_temp_path $ng/f; uwsgi_temp_path $ng/u; scgi_temp_path $ng/s;
  include $ng/upstream.conf;
  include $ng/site.conf;
}
CONF
  nginx -p "$ng" -e "$ng/logs/error.log" -c "$ng/nginx.conf" &
  npid=$!
  pids+=($npid)
  until curl -sf "http://127.0.0.1:$nport/healthz" > /dev/null; do sleep 0.05; done
  t0=$(now)
  ls "$work/specs" | xargs -P $((2 * r)) -I{} curl -s -o /dev/null -w '%{http_code}\n' -X POST \
    -H 'Content-Type: application/json' --data-binary "@$work/specs/{}" "http://127.0.0.1:$nport/v1/meshes" > "$work/codes-$r"
  t1=$(now)
  ok=$(grep -c '^200$' "$work/codes-$r" || true)
  computes=0
  for p in "${ports[@]}"; do
    c=$(curl -s "http://127.0.0.1:$p/metrics" | sed -n 's/^cambium_cache_computes_total \(.*\)/\1/p')
    computes=$(python3 -c "print(int($computes + float('$c')))")
  done
  python3 -c "t=$t1-$t0; print(f'  {$r} replica(s): {$ok}/{$trees} answered 200 in {t:.2f} s: {$trees/t:.2f} meshes/s, {$computes} computes')"
  kill "$npid"
done

# Hits on a fresh replica: first every tree from the Redis tier, then from its own memory.
hport=$(start_replica hits)
timed() {  # mean and median of time_total over the specs, ms
  for i in $(seq 1 "$trees"); do
    curl -s -o /dev/null -w '%{time_total}\n' -X POST -H 'Content-Type: application/json' \
      --data-binary "@$work/specs/$i.json" "http://127.0.0.1:$hport/v1/meshes"
  done | python3 -c "import sys,statistics as s; v=[float(x)*1e3 for x in sys.stdin]; print(f'mean {s.mean(v):.2f} ms, median {s.median(v):.2f} ms')"
}
echo "hits on a fresh replica (POST /v1/meshes, JSON answer, curl time_total):"
echo "  Redis-tier hit: $(timed)"
echo "  local hit:      $(timed)"
remote=$(curl -s "http://127.0.0.1:$hport/metrics" | sed -n 's/^cambium_cache_remote_hits_total \(.*\)/\1/p')
echo "  (the fresh replica's remote hits: $remote)"
bytes=$(du -sb "$work/cache-hits" | cut -f1)
echo "  mean asset size: $(python3 -c "print(f'{$bytes/$trees/1e6:.2f} MB')")"
