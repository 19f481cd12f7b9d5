# Builds both binaries; run the same image as coordinator or worker.
#   DOCKER_BUILDKIT=1 docker build -f deploy/Dockerfile -t i2s-sweep:0.1.0 .
# The tag is the workspace version (Cargo.toml); the manifests in deploy/ pin it, never
# `:latest`. deploy/Dockerfile.dockerignore keeps target/ (tens of GB), .git, databases
# and secrets out of the build context (BuildKit reads it because it sits beside this file).

# Base images are pinned to a Rust release and a Debian point release, both bookworm, so
# the binaries link against the same glibc they run with. For fully reproducible builds,
# pin the digests too (`docker buildx imagetools inspect rust:1.95.0-bookworm`) and write
# `FROM rust:1.95.0-bookworm@sha256:…`.
FROM rust:1.95.0-bookworm AS build
WORKDIR /src
COPY . .
RUN cargo build --release --locked -p i2s-coordinator -p i2s-worker

FROM debian:12.11-slim
# ca-certificates: for coordinators behind a publicly trusted certificate; the default
# deployment verifies against its own CA (I2S_TLS_CA).
RUN apt-get update \
 && DEBIAN_FRONTEND=noninteractive apt-get install -y --no-install-recommends ca-certificates \
 && rm -rf /var/lib/apt/lists/*
# A fixed numeric UID/GID (10001): Kubernetes' runAsNonRoot can only verify a numeric
# user, and deploy/k8s/*.yaml sets runAsUser/runAsGroup/fsGroup to the same 10001.
# /var/lib/i2s holds the database (a volume), /var/cache/i2s the worker's input cache;
# both are created owned by the user so that fresh Docker volumes inherit the ownership.
RUN groupadd --system --gid 10001 i2s \
 && useradd --system --uid 10001 --gid 10001 --home-dir /var/lib/i2s --no-create-home \
        --shell /usr/sbin/nologin i2s \
 && install -d -o 10001 -g 10001 -m 0750 /var/lib/i2s /var/cache/i2s
COPY --from=build /src/target/release/coordinator /usr/local/bin/coordinator
COPY --from=build /src/target/release/worker /usr/local/bin/worker
COPY --from=build /src/data /opt/i2s-sweep/data
COPY --from=build /src/studies /opt/i2s-sweep/studies
USER 10001:10001
WORKDIR /var/lib/i2s
ENV RUST_LOG=info \
    I2S_CACHE_DIR=/var/cache/i2s
# Both binaries stop gracefully on SIGINT (ctrl-c); the worker also on SIGTERM. Docker,
# containerd and CRI-O send the image's STOPSIGNAL when stopping a container.
STOPSIGNAL SIGINT
# 7070: the gRPC API (TLS). 7071: the plaintext gRPC health service only, for probes.
EXPOSE 7070 7071
# No default that listens on a public address without credentials: the command is given
# by docker-compose.yml / the Kubernetes manifests (`coordinator serve …` or `worker`).
CMD ["coordinator", "--help"]
