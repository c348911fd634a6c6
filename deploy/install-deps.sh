#!/usr/bin/env bash
# Installs every Debian 12 package Cambium needs to build, test and benchmark.
# Idempotent: packages already present are skipped, apt-get runs only when needed.
# usage: deploy/install-deps.sh   (run as root, or with sudo on PATH)
set -euo pipefail

PKGS=(
  build-essential cmake pkg-config git ca-certificates
  pocl-opencl-icd opencl-headers opencl-clhpp-headers ocl-icd-opencl-dev clinfo
  libopenvdb-dev libtbb-dev libboost-iostreams-dev libblosc-dev zlib1g-dev
  libdraco-dev draco libeigen3-dev libmeshoptimizer-dev
  nlohmann-json3-dev libcpp-httplib-dev libssl-dev
  libgtest-dev libgmock-dev
  clang libclang-rt-14-dev llvm
  python3 python3-openvdb
  wrk nginx systemd  # systemd: systemd-analyze verify of deploy/systemd in the deploy lint
  libhiredis-dev redis-server prometheus
  chromium
)
# Node.js and npm build the web viewer (client/web, bundled into cambiumd) and run the
# Khronos glTF-Validator and the browser test (chromium, above) in the tests.
if ! command -v node >/dev/null 2>&1 || ! command -v npm >/dev/null 2>&1; then PKGS+=(nodejs npm); fi

missing=()
for p in "${PKGS[@]}"; do
  if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed"; then
    missing+=("$p")
  fi
done

if ((${#missing[@]})); then
  SUDO=""
  if [[ $(id -u) -ne 0 ]]; then SUDO="sudo"; fi
  echo "install-deps: installing ${missing[*]}" >&2
  export DEBIAN_FRONTEND=noninteractive
  $SUDO apt-get update -qq
  $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}"
else
  echo "install-deps: all packages present" >&2
fi
