#!/usr/bin/env bash
# deploy_lint.sh must fail on a broken deploy/: each case copies deploy/ and tests/deploy/
# into a temporary source tree, breaks one thing, runs the lint on it and expects a
# failure naming the thing (the same lint passes on the unbroken copy first).
# usage: deploy_lint_negative.sh BUILD_DIR SOURCE_DIR
set -euo pipefail
build=$1 src=$(cd "$2" && pwd)
lint=$src/tests/deploy/deploy_lint.sh
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
failures=0 cases=0

fresh() {  # a copy of the parts of the tree the lint reads
  rm -rf "$work/src"
  mkdir -p "$work/src/tests"
  cp -r "$src/deploy" "$work/src/deploy"
  cp -r "$src/tests/deploy" "$work/src/tests/deploy"
}

# expect_failure NAME FILE SED-SCRIPT EXPECTED-OUTPUT
expect_failure() {
  local name=$1 file=$2 script=$3 expected=$4
  cases=$((cases + 1))
  fresh
  cp "$work/src/$file" "$work/before"
  if [[ $script == DELETE ]]; then  # the file, and its line in the kustomization
    rm "$work/src/$file"
    sed -i "/^  - $(basename "$file")\$/d" "$work/src/deploy/k8s/kustomization.yaml"
  else
    sed -i -e "$script" "$work/src/$file"
  fi
  if [[ -f $work/src/$file ]] && cmp -s "$work/before" "$work/src/$file"; then
    echo "FAIL [$name]: the breakage did not change $file"
    failures=$((failures + 1))
    return
  fi
  local rc=0
  "$lint" "$build" "$work/src" > "$work/out" 2>&1 || rc=$?
  if [[ $rc -eq 0 ]]; then
    echo "FAIL [$name]: the lint passed"
    failures=$((failures + 1))
  elif ! grep -qF -- "$expected" "$work/out"; then
    echo "FAIL [$name]: the lint failed (exit $rc) without \"$expected\":"
    tail -5 "$work/out"
    failures=$((failures + 1))
  else
    echo "ok   [$name]: $(grep -F -m1 -- "$expected" "$work/out")"
  fi
}

# The unbroken copy passes (so each failure below is the breakage's).
fresh
"$lint" "$build" "$work/src" > "$work/out" 2>&1 || { cat "$work/out"; echo "FAIL: the lint fails on an unbroken copy"; exit 1; }
echo "ok   [control]: the unbroken copy passes"

D=deploy/docker/Dockerfile K=deploy/k8s S=deploy/systemd/cambiumd.service
expect_failure "runtime -dev package" $D 's/libopenvdb10.0 /libopenvdb-dev /' "installs libopenvdb-dev (a -dev package)"
expect_failure "runtime build tool" $D 's/libdraco7 /libdraco7 cmake /' "installs cmake (a build tool)"
expect_failure "runtime install-deps" $D '/^FROM debian:12.12-slim/a RUN deploy/install-deps.sh' "runtime stage runs install-deps.sh"
expect_failure "unpinned FROM" $D 's/^FROM debian:12.12-slim/FROM debian:12-slim/' "is not pinned"
expect_failure "FROM latest" $D 's/^FROM debian:12.12 AS build/FROM debian:latest AS build/' "is not pinned"
expect_failure "single stage" $D '/^FROM debian:12.12 AS build/,/--target cambiumd cambium$/d' "stage(s)"
expect_failure "no USER" $D '/^USER /d' "sets no USER"
expect_failure "USER root" $D 's/^USER 999:999/USER root/' "runs as root"
expect_failure "Dockerfile syntax" $D 's/^EXPOSE 8080 9090/EXPOSE eighty/' "FAIL Dockerfile: line"
expect_failure "unit unknown key" $S 's/^KillMode=mixed/KillMode=mixed\nKillModus=mixed/' "Unknown key"
expect_failure "unit bad value" $S 's/^Restart=on-failure/Restart=sometimes/' "FAIL systemd-analyze verify"
expect_failure "unit relative ExecStart" $S 's#^ExecStart=/opt/cambium/build/server/cambiumd/cambiumd#ExecStart=opt/cambium/build/server/cambiumd/cambiumd#' "ExecStart does not run"
expect_failure "writable root fs" $K/deployment.yaml 's/readOnlyRootFilesystem: true/readOnlyRootFilesystem: false/' "readOnlyRootFilesystem is not true"
expect_failure "privilege escalation" $K/batch-job.yaml 's/allowPrivilegeEscalation: false/allowPrivilegeEscalation: true/' "allowPrivilegeEscalation is not false"
expect_failure "capabilities kept" $K/redis.yaml 's/drop: \["ALL"\]/drop: ["NET_RAW"]/' "capabilities do not drop ALL"
expect_failure "no seccomp" $K/batch-job.yaml '/seccompProfile:/,/type: RuntimeDefault/d' "no RuntimeDefault seccomp profile"
expect_failure "root Redis" $K/redis.yaml 's/runAsNonRoot: true/runAsNonRoot: false/g' "runAsNonRoot is not set"
expect_failure "/tmp not a volume" $K/deployment.yaml '/mountPath: \/tmp/d' "/tmp is written but is not on a writable volume"
expect_failure "cambium latest" $K/kustomization.yaml 's/newTag: "0.1.0"/newTag: latest/' "is not pinned"
expect_failure "Redis unpinned" $K/redis.yaml 's/image: redis:7.0.15-bookworm/image: redis:7/' "is not pinned to a release"
expect_failure "Redis without password" $K/redis.yaml 's/requirepass/port/' "without requirepass"
expect_failure "cambiumd without password" $K/deployment.yaml '/name: CAMBIUM_REDIS_PASSWORD_FILE/,+1d' "CAMBIUM_REDIS_PASSWORD_FILE is not set"
expect_failure "no NetworkPolicy" $K/network-policy.yaml DELETE "no NetworkPolicy selects the Redis pods"
expect_failure "Redis open to all pods" $K/network-policy.yaml '0,/        - podSelector:/s//        - namespaceSelector: {}\n          podSelector:/' "not only cambiumd pods"
expect_failure "metrics on the API port" $K/deployment.yaml 's/"--metrics-listen", "0.0.0.0:9090"//' "not on its own port"
expect_failure "metrics in the Service" $K/service.yaml 's/targetPort: http/targetPort: metrics/' "exposes the metrics port"
expect_failure "metrics open to all" $K/network-policy.yaml 's#- namespaceSelector: {}#- ipBlock: {cidr: 0.0.0.0/0}#' "open beyond the pod network"

echo "$cases cases, $failures failures"
((failures == 0))
