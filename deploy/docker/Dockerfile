# cambiumd on Debian 12, built with the same install script as a developer machine and CI.
#   docker build -f deploy/docker/Dockerfile -t cambium .
#   docker run -p 8080:8080 cambium
FROM debian:12 AS build
WORKDIR /src
COPY . .
RUN deploy/install-deps.sh && cmake -S . -B build -DCMAKE_BUILD_TYPE=Release \
    && cmake --build build -j"$(nproc)" --target cambiumd cambium

FROM debian:12
# The runtime libraries only: the same script installs the -dev packages (which pull
# them in); a slimmer list is a later optimisation.
COPY deploy/install-deps.sh /tmp/install-deps.sh
RUN /tmp/install-deps.sh && rm -rf /var/lib/apt/lists/* /tmp/install-deps.sh \
    && useradd --system --home /var/cache/cambium cambium \
    && mkdir -p /var/cache/cambium && chown cambium /var/cache/cambium
COPY --from=build /src/build/server/cambiumd/cambiumd /src/build/client/cambium /usr/local/bin/
USER cambium
ENV CAMBIUM_CACHE_DIR=/var/cache/cambium/assets POCL_CACHE_DIR=/var/cache/cambium/pocl
EXPOSE 8080
ENTRYPOINT ["/usr/local/bin/cambiumd", "--listen", "0.0.0.0:8080"]
