# Multi-stage build: compile recmv with the stable toolchain, ship only the binary on a slim runtime.
FROM rust:1.95-slim-bookworm AS build
WORKDIR /src
COPY Cargo.toml Cargo.lock ./
COPY src ./src
COPY templates ./templates
COPY benches ./benches
COPY tests ./tests
RUN cargo build --release --locked --bin recmv

FROM debian:bookworm-slim
RUN useradd --system --home /var/lib/recmv --create-home recmv
COPY --from=build /src/target/release/recmv /usr/local/bin/recmv
USER recmv
WORKDIR /var/lib/recmv
ENTRYPOINT ["/usr/local/bin/recmv"]
CMD ["--help"]
