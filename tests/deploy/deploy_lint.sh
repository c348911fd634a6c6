#!/usr/bin/env bash
# Checks deploy/, and fails on the first thing wrong:
#  - the nginx front parses (nginx -t, Debian's nginx);
#  - the kustomization renders (kubectl kustomize when kubectl is installed; Debian 12 has
#    no package for it, so otherwise the resource files themselves, with the
#    kustomization's images), every Kubernetes document validates against the API schemas
#    (kubernetes-models from npm, pinned by tests/deploy/package-lock.json), and the
#    manifests have the probes, hardening, pinned images, Redis password, NetworkPolicies
#    and private metrics port of issues 11 and 22 (validate_k8s.mjs);
#  - the Dockerfile validates (dockerfile-utils) and has a build stage with
#    deploy/install-deps.sh and a runtime stage with run-time packages only, pinned bases
#    and a non-root USER (check_dockerfile.mjs);
#  - the systemd unit verifies (systemd-analyze verify, its binary path pointed at the
#    build's cambiumd): any error or warning fails.
# tests/deploy/deploy_lint_negative.sh runs this on broken copies and expects each to fail.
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
cp "$src/tests/deploy/validate_k8s.mjs" "$src/tests/deploy/check_dockerfile.mjs" "$tools/"
node "$tools/validate_k8s.mjs" "$work/k8s.yaml" "$src/deploy/k8s/kustomization.yaml"

# Dockerfile.
node "$tools/check_dockerfile.mjs" "$src/deploy/docker/Dockerfile"

# systemd unit: verified as installed, with ExecStart's binary (/opt/cambium/...) pointed
# at this build's cambiumd (or a stand-in when it is not built), since verify checks that
# it is executable. Warnings (unknown keys, bad values) count as failures.
if ! command -v systemd-analyze >/dev/null 2>&1; then
  echo "FAIL systemd-analyze not installed (deploy/install-deps.sh installs systemd)"
  exit 1
fi
unit=$src/deploy/systemd/cambiumd.service
grep -q '^ExecStart=/opt/cambium/build/server/cambiumd/cambiumd ' "$unit" || {
  echo "FAIL $unit: ExecStart does not run /opt/cambium/build/server/cambiumd/cambiumd"
  exit 1
}
bin=$build/server/cambiumd/cambiumd
if [[ ! -x $bin ]]; then
  bin=$work/cambiumd
  printf '#!/bin/sh\n' > "$bin" && chmod +x "$bin"
fi
mkdir -p "$work/systemd"
sed "s#/opt/cambium/build/server/cambiumd/cambiumd#$bin#" "$unit" > "$work/systemd/cambiumd.service"
rc=0
out=$(systemd-analyze verify --man=no "$work/systemd/cambiumd.service" 2>&1) || rc=$?
if [[ $rc -ne 0 || -n $out ]]; then
  echo "FAIL systemd-analyze verify deploy/systemd/cambiumd.service (exit $rc):"
  echo "$out"
  exit 1
fi
echo "systemd: deploy/systemd/cambiumd.service verifies"
echo "deploy: ok"
