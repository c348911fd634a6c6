#!/usr/bin/env bash
# HTTP serving benchmark (not a test; issue 3 part 9).
#  1. A cached ~100 KB GLB served by cambiumd against the identical bytes served by nginx
#     as a static file, both on loopback, measured with wrk in the same run:
#     wrk -t2 -c8 -d10s --latency, rounds cambiumd, nginx, cambiumd, nginx; the medians
#     of the two rounds are reported (Requests/sec, p50, p99) with the ratios.
#  2. POST /v1/meshes for the 1,000-internode benchmark tree at voxel 0.01: cold (first
#     request on a fresh cache) and cached (median of 5 repeats) latency from curl.
# Then checks that /metrics counted the requests.
# usage: tests/bench/http_bench.sh
# env:   CAMBIUM_BUILD_DIR (default build), WRK_DURATION (10s), WRK_CONNECTIONS (8),
#        WRK_THREADS (2), ASSET_VOXEL (0.0185: two-branch.json at this voxel is ~100 KB),
#        KEEP_TMP=1 keeps the temporary folder (configs, wrk outputs, logs)
set -euo pipefail
root=$(cd "$(dirname "$0")/../.." && pwd)
build=${CAMBIUM_BUILD_DIR:-$root/build}
gen=$root/../shared/bench/gen_tree.py
duration=${WRK_DURATION:-10s}
conns=${WRK_CONNECTIONS:-8}
threads=${WRK_THREADS:-2}
asset_voxel=${ASSET_VOXEL:-0.0185}

"$root/deploy/install-deps.sh"
for tool in wrk nginx curl python3; do
  command -v "$tool" >/dev/null 2>&1 || [[ -x /usr/sbin/$tool ]] || { echo "http_bench: $tool missing" >&2; exit 1; }
done
nginx_bin=$(command -v nginx || echo /usr/sbin/nginx)
cambiumd=$build/server/cambiumd/cambiumd
if [[ ! -x $cambiumd ]]; then
  cmake -S "$root" -B "$build" -DCMAKE_BUILD_TYPE=Release >/dev/null
  cmake --build "$build" --target cambiumd -j"$(nproc)"
fi
export POCL_CACHE_DIR=${POCL_CACHE_DIR:-$build/pocl-cache}

tmp=$(mktemp -d "${TMPDIR:-/tmp}/cambium-http-bench.XXXXXX")
cambium_pid="" nginx_pid=""
cleanup() {
  local rc=$?
  if [[ -n $cambium_pid ]] && kill -0 "$cambium_pid" 2>/dev/null; then
    kill -TERM "$cambium_pid" 2>/dev/null || true
    for _ in $(seq 50); do kill -0 "$cambium_pid" 2>/dev/null || break; sleep 0.1; done
    kill -KILL "$cambium_pid" 2>/dev/null || true
  fi
  if [[ -n $nginx_pid ]] && kill -0 "$nginx_pid" 2>/dev/null; then
    kill -QUIT "$nginx_pid" 2>/dev/null || true
    for _ in $(seq 50); do kill -0 "$nginx_pid" 2>/dev/null || break; sleep 0.1; done
    kill -KILL "$nginx_pid" 2>/dev/null || true
  fi
  wait 2>/dev/null || true
  [[ -n ${KEEP_TMP:-} ]] && echo "http_bench: kept $tmp" >&2 || rm -rf "$tmp"
  exit "$rc"
}
trap cleanup EXIT
trap 'exit 130' INT TERM

free_port() {
  python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])'
}
wait_for() {  # url [tries of 0.1 s]
  local i
  for i in $(seq "${2:-300}"); do curl -sf -o /dev/null "$1" && return 0; sleep 0.1; done
  echo "http_bench: $1 did not answer" >&2; return 1
}
json_field() { python3 -c 'import json,sys; print(json.load(open(sys.argv[1]))[sys.argv[2]])' "$@"; }

# ---- cambiumd on a free port (it binds port 0 itself) with a fresh cache ------------------
"$cambiumd" --listen 127.0.0.1:0 --cache-dir "$tmp/cache" >"$tmp/cambiumd.out" 2>"$tmp/cambiumd.err" &
cambium_pid=$!
for _ in $(seq 100); do grep -q 'listening on' "$tmp/cambiumd.out" 2>/dev/null && break; sleep 0.1; done
cport=$(sed -n 's#.*listening on http://127\.0\.0\.1:\([0-9]*\).*#\1#p' "$tmp/cambiumd.out")
[[ -n $cport ]] || { cat "$tmp/cambiumd.err" >&2; exit 1; }
cbase=http://127.0.0.1:$cport
wait_for "$cbase/readyz" 600

# ---- the ~100 KB asset ----------------------------------------------------------------
python3 - "$root/proto/examples/two-branch.json" "$asset_voxel" >"$tmp/asset-spec.json" <<'EOF'
import json, sys
spec = json.load(open(sys.argv[1]))
spec["mesh"]["voxel_size"] = float(sys.argv[2])
json.dump(spec, sys.stdout)
EOF
curl -sf "$cbase/v1/meshes" -H 'Content-Type: application/json' --data-binary @"$tmp/asset-spec.json" \
  -o "$tmp/asset-meta.json"
asset=$(json_field "$tmp/asset-meta.json" asset)
bytes=$(json_field "$tmp/asset-meta.json" bytes)
if ((bytes < 90000 || bytes > 110000)); then
  echo "http_bench: asset is $bytes bytes, not ~100 KB; set ASSET_VOXEL" >&2; exit 1
fi
curl -sf "$cbase$asset" -o "$tmp/cambium.glb"

# ---- nginx: its own prefix and config, 1 worker, serving the same bytes at the same path ----
nport=$(free_port)
nbase=http://127.0.0.1:$nport
mkdir -p "$tmp/nginx/logs" "$tmp/nginx/tmp" "$tmp/www$(dirname "$asset")"
cp "$tmp/cambium.glb" "$tmp/www$asset"
# run as root, nginx's worker is an unprivileged user (www-data): let it reach the file
chmod -R a+rX "$tmp/www"; chmod a+x "$tmp"
cat >"$tmp/nginx/nginx.conf" <<EOF
daemon off;
master_process on;
worker_processes 1;
pid $tmp/nginx/nginx.pid;
error_log $tmp/nginx/logs/error.log warn;
events { worker_connections 1024; }
http {
  types { model/gltf-binary glb; }
  default_type application/octet-stream;
  sendfile on;
  # tcp_nopush stays at its default (off): Debian's "tcp_nopush on" gave nginx p99s of
  # 25-43 ms here against 3-21 ms without it, so off is the fairer peer for the tail
  tcp_nodelay on;
  access_log off;
  client_body_temp_path $tmp/nginx/tmp/body;
  proxy_temp_path $tmp/nginx/tmp/proxy;
  fastcgi_temp_path $tmp/nginx/tmp/fastcgi;
  uwsgi_temp_path $tmp/nginx/tmp/uwsgi;
  scgi_temp_path $tmp/nginx/tmp/scgi;
  server {
    listen 127.0.0.1:$nport;
    root $tmp/www;
    location / { add_header Cache-Control "public, max-age=31536000, immutable"; }
  }
}
EOF
"$nginx_bin" -p "$tmp/nginx" -c "$tmp/nginx/nginx.conf" -e "$tmp/nginx/logs/error.log" \
  >"$tmp/nginx/stdout" 2>&1 &
nginx_pid=$!
wait_for "$nbase$asset" 100 || { tail -n 5 "$tmp/nginx/logs/error.log" >&2; exit 1; }
nginx_workers=$(pgrep -P "$nginx_pid" | wc -l)

curl -sf "$nbase$asset" -o "$tmp/nginx.glb"
cmp "$tmp/cambium.glb" "$tmp/nginx.glb"
echo "http_bench: asset $asset, $bytes bytes, identical from cambiumd ($cbase) and nginx ($nbase)"

# ---- wrk --------------------------------------------------------------------------------
to_ms() {  # wrk's "123.45us" / "1.20ms" / "1.00s" / "1.00m" -> milliseconds
  awk -v v="$1" 'BEGIN { n = v + 0; u = v; sub(/^[0-9.]+/, "", u);
    f = (u == "us") ? 0.001 : (u == "ms") ? 1 : (u == "s") ? 1000 : (u == "m") ? 60000 : -1;
    if (f < 0) { print "nan"; exit 1 } printf "%.3f", n * f }'
}
declare -A rps p50 p99 reqs
run_wrk() {  # name url round
  local name=$1 url=$2 round=$3 out=$tmp/wrk-$1-$3.txt
  wrk -t"$threads" -c"$conns" -d"$duration" --latency "$url" >"$out"
  if grep -qE 'Non-2xx|Socket errors' "$out"; then
    echo "http_bench: $name round $round had errors:" >&2; cat "$out" >&2; exit 1
  fi
  rps[$name,$round]=$(awk '/^Requests\/sec:/ { print $2 }' "$out")
  p50[$name,$round]=$(to_ms "$(awk '$1 == "50%" { print $2 }' "$out")")
  p99[$name,$round]=$(to_ms "$(awk '$1 == "99%" { print $2 }' "$out")")
  reqs[$name,$round]=$(awk '/requests in/ { print $1 }' "$out")
  printf '  round %d %-8s %10.0f req/s  p50 %7.3f ms  p99 %7.3f ms  (%s requests)\n' "$round" "$name" \
    "${rps[$name,$round]}" "${p50[$name,$round]}" "${p99[$name,$round]}" "${reqs[$name,$round]}"
}
median2() { awk -v a="$1" -v b="$2" 'BEGIN { printf "%.3f", (a + b) / 2 }'; }

# warm both (page cache, connections, branch predictors), then two alternating rounds
wrk -t"$threads" -c"$conns" -d2s "$cbase$asset" >/dev/null
wrk -t"$threads" -c"$conns" -d2s "$nbase$asset" >/dev/null
echo "http_bench: wrk -t$threads -c$conns -d$duration --latency; cambiumd: $(sed -n 's/^cambiumd: cache .*), //p' "$tmp/cambiumd.err" | head -1); $("$nginx_bin" -v 2>&1 | sed 's/^nginx version: //'): $nginx_workers worker process (sendfile on, access_log off)"
for round in 1 2; do
  run_wrk cambiumd "$cbase$asset" "$round"
  run_wrk nginx "$nbase$asset" "$round"
done
for n in cambiumd nginx; do
  rps[$n]=$(median2 "${rps[$n,1]}" "${rps[$n,2]}")
  p50[$n]=$(median2 "${p50[$n,1]}" "${p50[$n,2]}")
  p99[$n]=$(median2 "${p99[$n,1]}" "${p99[$n,2]}")
done
rps_ratio=$(awk -v a="${rps[cambiumd]}" -v b="${rps[nginx]}" 'BEGIN { printf "%.2f", a / b }')
p99_ratio=$(awk -v a="${p99[cambiumd]}" -v b="${p99[nginx]}" 'BEGIN { printf "%.2f", a / b }')
verdict() { awk -v x="$1" -v op="$2" -v t="$3" 'BEGIN { ok = (op == ">=") ? x >= t : x <= t; print ok ? "met" : "NOT met" }'; }

echo
echo "| server ($bytes B asset, medians of 2 rounds) | req/s | p50 ms | p99 ms |"
echo "|---|---|---|---|"
for n in cambiumd nginx; do
  printf '| %s | %.0f | %.3f | %.3f |\n' "$n" "${rps[$n]}" "${p50[$n]}" "${p99[$n]}"
done
echo
echo "req/s cambiumd / nginx: $rps_ratio (target >= 0.8: $(verdict "$rps_ratio" '>=' 0.8))"
echo "p99   cambiumd / nginx: $p99_ratio (target <= 1.0: $(verdict "$p99_ratio" '<=' 1.0))"

# ---- POST /v1/meshes, 1,000-internode tree at voxel 0.01: cold and cached ---------------
python3 - "$gen" >"$tmp/tree1000.json" <<'EOF'
import json, subprocess, sys
skeleton = json.loads(subprocess.run([sys.executable, sys.argv[1], "1000", "--seed", "1"],
                                     check=True, capture_output=True, text=True).stdout)
json.dump({"skeleton": skeleton, "mesh": {"voxel_size": 0.01}}, sys.stdout)
EOF
post_tree() {  # prints "curl_seconds cache server_total_ms bytes"
  local t
  t=$(curl -sf -o "$tmp/tree-meta.json" -w '%{time_total}' "$cbase/v1/meshes" \
        -H 'Content-Type: application/json' --data-binary @"$tmp/tree1000.json")
  python3 - "$tmp/tree-meta.json" "$t" <<'EOF'
import json, sys
m = json.load(open(sys.argv[1]))
print(sys.argv[2], m["cache"], m["timings_ms"]["total"], m["bytes"])
EOF
}
read -r cold_s cold_cache cold_server tree_bytes < <(post_tree)
[[ $cold_cache == miss ]] || { echo "http_bench: the cold request was a cache $cold_cache" >&2; exit 1; }
hits=() hit_server=()
for _ in 1 2 3 4 5; do
  read -r s c st _ < <(post_tree)
  [[ $c == hit ]] || { echo "http_bench: a repeat was a cache $c" >&2; exit 1; }
  hits+=("$s") hit_server+=("$st")
done
cached_s=$(printf '%s\n' "${hits[@]}" | sort -g | sed -n 3p)
cached_server=$(printf '%s\n' "${hit_server[@]}" | sort -g | sed -n 3p)
echo
echo "POST /v1/meshes, 1,000-internode tree (gen_tree.py 1000 --seed 1), voxel 0.01, glb $tree_bytes B:"
awk -v c="$cold_s" -v s="$cold_server" 'BEGIN { printf "  cold (fresh cache, miss): %.1f ms (server total %.1f ms)\n", c * 1000, s }'
awk -v c="$cached_s" -v s="$cached_server" \
  'BEGIN { printf "  cached (hit, median of 5): %.2f ms (server total %.2f ms)\n", c * 1000, s }'
echo "  repeats ms: $(printf '%s\n' "${hits[@]}" | awk '{ printf "%s%.2f", (NR > 1) ? " " : "", $1 * 1000 }')"

# ---- /metrics counted the requests ----------------------------------------------------
curl -sf "$cbase/metrics" -o "$tmp/metrics.txt"
wrk_total=0
for f in "$tmp"/wrk-cambiumd-*.txt; do wrk_total=$((wrk_total + $(awk '/requests in/ { print $1 }' "$f"))); done
asset_200=$(awk -F' ' '/^cambium_http_requests_total\{route="\/v1\/assets\/\{key\}\.\{ext\}",status="200"\}/ { print $2 }' "$tmp/metrics.txt")
mesh_200=$(awk -F' ' '/^cambium_http_requests_total\{route="\/v1\/meshes",status="200"\}/ { print $2 }' "$tmp/metrics.txt")
echo
echo "/metrics:"
grep -E '^cambium_http_requests_total|^cambium_mesh_requests_total' "$tmp/metrics.txt" | sed 's/^/  /'
# the measured rounds plus the warm-up and the download, so at least the measured count
if awk -v m="${asset_200:-0}" -v w="$wrk_total" 'BEGIN { exit !(m >= w && w > 0) }' &&
   awk -v m="${mesh_200:-0}" 'BEGIN { exit !(m >= 7) }'; then
  echo "  asset 200s counted: ${asset_200} >= $wrk_total measured wrk requests; mesh 200s: ${mesh_200} (>= 7)"
else
  echo "http_bench: /metrics did not count the requests (assets ${asset_200:-none} < $wrk_total or meshes ${mesh_200:-none} < 7)" >&2
  exit 1
fi
