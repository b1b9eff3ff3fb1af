# Multi-stage build: compile recmv with the stable toolchain, ship only the binary on a slim runtime that
# runs the service on 0.0.0.0:8080 with API keys required (mount the key file at /run/secrets/recmv-api-keys).
FROM rust:1.95-slim-bookworm AS build
WORKDIR /src
COPY Cargo.toml Cargo.lock ./
# migrations/ and openapi/ are compiled into the binary (sqlx::migrate!, include_str!); benches/ and
# tests/ are named by the manifest.
COPY src ./src
COPY templates ./templates
COPY migrations ./migrations
COPY openapi ./openapi
COPY benches ./benches
COPY tests ./tests
RUN cargo build --release --locked --bin recmv

FROM debian:bookworm-slim
# CA certificates: webhooks are https, verified against the system's roots (rustls, no OpenSSL).
RUN apt-get update && apt-get install -y --no-install-recommends ca-certificates \
    && rm -rf /var/lib/apt/lists/* \
    && useradd --system --home /var/lib/recmv --create-home recmv \
    && mkdir -p /var/lib/recmv/data && chown recmv /var/lib/recmv/data
COPY --from=build /src/target/release/recmv /usr/local/bin/recmv
USER recmv
WORKDIR /var/lib/recmv
# Without a key file the server refuses a non-loopback bind, so this image never serves unauthenticated.
ENV RECMV_BIND=0.0.0.0:8080 \
    RECMV_DATA_DIR=/var/lib/recmv/data \
    RECMV_DATABASE_URL=sqlite:///var/lib/recmv/data/recmv.db \
    RECMV_API_KEYS=/run/secrets/recmv-api-keys \
    RUST_LOG=info
VOLUME ["/var/lib/recmv/data"]
EXPOSE 8080
ENTRYPOINT ["/usr/local/bin/recmv"]
CMD ["serve"]
