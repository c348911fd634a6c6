# cambiumd and the cambium client on Debian 12, in two stages:
#  - build: the same install script as a developer machine and CI
#    (deploy/install-deps.sh), then the Release build of the two binaries;
#  - runtime: Debian 12 slim with only the shared libraries the binaries load, no
#    compiler and no -dev package. The list is what `ldd` names, each library by its
#    Debian package (docs/operations.md, "Deployment files"). PoCL compiles OpenCL
#    kernels at run time, so libpocl2 pulls in clang-15 and LLVM: a run-time need of
#    PoCL, not a build tool.
# Both bases are pinned to a Debian 12 point release. deploy/k8s runs the image as uid
# 999 with a read-only root filesystem; only /var/cache/cambium and /tmp are written.
#   docker build -f deploy/docker/Dockerfile -t registry.example.com/cambium:0.1.0 .
#   docker run -p 8080:8080 registry.example.com/cambium:0.1.0
FROM debian:12.12 AS build
WORKDIR /src
COPY . .
RUN deploy/install-deps.sh && cmake -S . -B build -DCMAKE_BUILD_TYPE=Release \
    && cmake --build build -j"$(nproc)" --target cambiumd cambium

FROM debian:12.12-slim AS runtime
RUN apt-get update \
    && DEBIAN_FRONTEND=noninteractive apt-get install -y --no-install-recommends \
       libopenvdb10.0 libtbb12 libboost-iostreams1.74.0 libblosc1 \
       libdraco7 libmeshoptimizer2d libcpp-httplib0.11 libssl3 libhiredis0.14 zlib1g \
       ocl-icd-libopencl1 pocl-opencl-icd \
    && rm -rf /var/lib/apt/lists/* \
    && groupadd --system --gid 999 cambium \
    && useradd --system --uid 999 --gid 999 --home-dir /var/cache/cambium --shell /usr/sbin/nologin cambium \
    && mkdir -p /var/cache/cambium && chown cambium:cambium /var/cache/cambium
COPY --from=build /src/build/server/cambiumd/cambiumd /src/build/client/cambium /usr/local/bin/
# cambium (uid/gid 999), numeric so that a runtime can check it is not root.
USER 999:999
ENV CAMBIUM_CACHE_DIR=/var/cache/cambium/assets POCL_CACHE_DIR=/var/cache/cambium/pocl
# 8080: the API; 9090: /metrics when run with --metrics-listen 0.0.0.0:9090 (deploy/k8s).
EXPOSE 8080 9090
ENTRYPOINT ["/usr/local/bin/cambiumd", "--listen", "0.0.0.0:8080"]
