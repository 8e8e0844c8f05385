# syntax=docker/dockerfile:1
# One image for every role of homogenizer (the CLI, `serve`, `worker`,
# `migrate`): docker-compose.yml and deploy/k8s/ run it with other arguments.
#   docker build -t homogenizer .
#   docker run -p 8080:8080 -v homogenizer-data:/data homogenizer
# Configuration comes from the environment (HOMOGENIZER_*, README "The job
# service"); give a PostgreSQL URL as a file (HOMOGENIZER_DATABASE_FILE, a
# compose or Kubernetes secret) or HOMOGENIZER_DATABASE, never as an argument.
#
# CI lints this file (hadolint, tests/deploy.rs); no container engine runs
# there or on the dev machine, so it has not been built (README "Deployment").

# The toolchain of the dev machine and CI (Cargo.toml's rust-version is the
# least the dependencies need, 1.94).
ARG RUST_IMAGE=rust:1.95.0-bookworm

FROM ${RUST_IMAGE} AS chef
# Debian's cmake builds NLopt's C library; pinning Debian point releases
# would break the build at each one, the base image tag pins the release.
# hadolint ignore=DL3008
RUN apt-get update \
    && apt-get install -y --no-install-recommends cmake \
    && rm -rf /var/lib/apt/lists/*
RUN cargo install cargo-chef --locked --version 0.1.78
# One profile for the dependency layer and the final build (they must match
# for the cooked dependencies to be reused): no debug info, stripped.
ENV CARGO_PROFILE_RELEASE_DEBUG=0 \
    CARGO_PROFILE_RELEASE_STRIP=symbols
WORKDIR /src

# The dependency graph only: this layer changes when Cargo.toml / Cargo.lock do.
FROM chef AS planner
COPY Cargo.toml Cargo.lock ./
COPY src ./src
COPY benches ./benches
RUN cargo chef prepare --recipe-path recipe.json

# Dependencies, cached until recipe.json changes; then the crate itself.
FROM chef AS builder
COPY --from=planner /src/recipe.json recipe.json
RUN cargo chef cook --release --locked --bin homogenizer --recipe-path recipe.json
COPY Cargo.toml Cargo.lock ./
COPY src ./src
COPY benches ./benches
COPY migrations ./migrations
RUN cargo build --release --locked --bin homogenizer

FROM debian:bookworm-slim
# curl for the HEALTHCHECK; ca-certificates for TLS to a managed database.
# hadolint ignore=DL3008
RUN apt-get update \
    && apt-get install -y --no-install-recommends curl ca-certificates \
    && rm -rf /var/lib/apt/lists/* \
    && useradd --system --create-home --uid 10001 --user-group homogenizer \
    && mkdir -p /data \
    && chown homogenizer:homogenizer /data
COPY --from=builder /src/target/release/homogenizer /usr/local/bin/homogenizer
USER 10001:10001
WORKDIR /data
VOLUME ["/data"]
# The defaults of a single container: the SQLite file (the default
# `homogenizer.db`, relative to the working directory) and the fine-model
# cache on the volume. No HOMOGENIZER_DATABASE here: it would conflict with
# a HOMOGENIZER_DATABASE_FILE given at run time.
ENV HOMOGENIZER_BIND=0.0.0.0:8080 \
    HOMOGENIZER_CACHE=/data/cache
EXPOSE 8080
# A worker answers /healthz on 8080 only with HOMOGENIZER_METRICS_BIND=0.0.0.0:8080.
HEALTHCHECK --interval=30s --timeout=3s --start-period=10s CMD ["curl", "-fsS", "http://127.0.0.1:8080/healthz"]
ENTRYPOINT ["homogenizer"]
CMD ["serve"]
