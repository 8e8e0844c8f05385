# Multi-stage build of the homogenizer CLI (the HTTP service arrives with its
# own issue and will reuse this image). Not built in CI: no Docker engine there.
FROM rust:1-bookworm AS builder
RUN apt-get update && apt-get install -y --no-install-recommends cmake && rm -rf /var/lib/apt/lists/*
WORKDIR /src
COPY Cargo.toml Cargo.lock ./
COPY src ./src
COPY benches ./benches
COPY migrations ./migrations
RUN cargo build --release --bin homogenizer

FROM debian:bookworm-slim
RUN useradd --system --create-home --uid 10001 homogenizer
COPY --from=builder /src/target/release/homogenizer /usr/local/bin/homogenizer
USER homogenizer
WORKDIR /home/homogenizer
ENTRYPOINT ["homogenizer"]
CMD ["--help"]
