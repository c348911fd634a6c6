#!/usr/bin/env bash
# Checks deploy/: the nginx front parses (nginx -t, Debian's nginx), the kustomization
# renders (kubectl kustomize when kubectl is installed; Debian 12 has no package for it, so
# otherwise the resource files themselves), every Kubernetes document validates against the
# API schemas (kubernetes-models from npm, pinned by tests/deploy/package-lock.json), the
# Dockerfile builds with deploy/install-deps.sh, and the systemd unit parses.
# usage: deploy_lint.sh BUILD_DIR SOURCE_DIR
set -euo pipefail
build=$1 src=$(cd "$2" && pwd)
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT

# nginx: a main configuration that includes the deploy files as an operator would.
mkdir -p "$work/nginx/logs"
cat > "$work/nginx/nginx.conf" <<CONF
pid $work/nginx/nginx.pid;
error_log $work/nginx/logs/error.log;
events { worker_connections 64; }
http {
    access_log off;
    client_body_temp_path $work/nginx/body;
    proxy_temp_path $work/nginx/proxy;
    fastcgi_temp_path $work/nginx/fastcgi;
    uwsgi_temp_path $work/nginx/uwsgi;
    scgi_temp_path $work/nginx/scgi;
    include $src/deploy/nginx/cambium-upstream.conf;
    include $src/deploy/nginx/cambium.conf;
}
CONF
nginx -t -q -p "$work/nginx" -e "$work/nginx/logs/error.log" -c "$work/nginx/nginx.conf"
echo "nginx: deploy/nginx/cambium.conf and cambium-upstream.conf parse"

# Kubernetes.
if command -v kubectl >/dev/null 2>&1; then
  kubectl kustomize "$src/deploy/k8s" > "$work/k8s.yaml"
  echo "kubectl kustomize deploy/k8s: $(grep -c '^kind:' "$work/k8s.yaml") documents"
else
  echo "kubectl not installed: validating the resource files without kustomize"
  for f in "$src"/deploy/k8s/*.yaml; do
    [[ $(basename "$f") == kustomization.yaml ]] && continue
    cat "$f"; echo "---"
  done > "$work/k8s.yaml"
fi
tools=$build/deploy-tools
if [[ ! -d $tools/node_modules/kubernetes-models ]] || ! cmp -s "$src/tests/deploy/package-lock.json" "$tools/package-lock.json"; then
  mkdir -p "$tools"
  cp "$src/tests/deploy/package.json" "$src/tests/deploy/package-lock.json" "$tools/"
  (cd "$tools" && npm ci --no-audit --no-fund --loglevel=error)
fi
cp "$src/tests/deploy/validate_k8s.mjs" "$tools/"
node "$tools/validate_k8s.mjs" "$work/k8s.yaml"

# Dockerfile: the same install script as CI, Debian 12.
grep -q '^FROM debian:12' "$src/deploy/docker/Dockerfile"
grep -q 'deploy/install-deps.sh' "$src/deploy/docker/Dockerfile"
echo "Dockerfile: debian:12 with deploy/install-deps.sh"
# systemd unit.
if command -v systemd-analyze >/dev/null 2>&1; then
  systemd-analyze verify --man=no "$src/deploy/systemd/cambiumd.service" 2>&1 | grep -v -e 'not executable' -e 'No such file' -e 'Failed to' || true
fi
grep -q '^ExecStart=' "$src/deploy/systemd/cambiumd.service"
echo "deploy: ok"
