# Multi-stage build of homogenizer (CLI and HTTP job service).
# Untested: the dev machine and CI have no Docker engine.
#   docker build -t homogenizer .
#   docker run -p 8080:8080 -v homogenizer-data:/data homogenizer
# The entrypoint is the binary, so any subcommand runs, e.g. the nodes of
# docker-compose.yml (one PostgreSQL database, several processes):
#   docker run homogenizer serve --role api --database postgres://...
#   docker run homogenizer worker --metrics-bind 0.0.0.0:8080 --database postgres://...
# (a worker serves /healthz, /readyz and /metrics only with --metrics-bind;
# without it, run it with --no-healthcheck)
FROM rust:1-bookworm AS builder
RUN apt-get update && apt-get install -y --no-install-recommends cmake && rm -rf /var/lib/apt/lists/*
WORKDIR /src
COPY Cargo.toml Cargo.lock ./
COPY src ./src
COPY benches ./benches
COPY migrations ./migrations
RUN cargo build --release --bin homogenizer

FROM debian:bookworm-slim
RUN apt-get update && apt-get install -y --no-install-recommends curl ca-certificates && rm -rf /var/lib/apt/lists/* \
    && useradd --system --create-home --uid 10001 homogenizer \
    && mkdir -p /data && chown homogenizer /data
COPY --from=builder /src/target/release/homogenizer /usr/local/bin/homogenizer
USER homogenizer
WORKDIR /data
VOLUME ["/data"]
ENV HOMOGENIZER_BIND=0.0.0.0:8080 \
    HOMOGENIZER_DATABASE=/data/homogenizer.db \
    HOMOGENIZER_CACHE=/data/cache
EXPOSE 8080
HEALTHCHECK --interval=30s --timeout=3s --start-period=10s CMD curl -fsS http://127.0.0.1:8080/healthz || exit 1
ENTRYPOINT ["homogenizer"]
CMD ["serve"]
