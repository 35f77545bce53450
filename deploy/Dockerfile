# meshdeploy service image: build with the Rust toolchain, run on a slim Debian as a
# non-root user.
#   docker build -f deploy/Dockerfile -t meshdeploy .
#   docker run -p 8080:8080 -p 50051:50051 meshdeploy
# syntax=docker/dockerfile:1

FROM rust:1-slim-bookworm AS build
WORKDIR /src
# Protobuf is compiled in crates/service/build.rs without a system protoc; nothing else
# to install.
COPY Cargo.toml Cargo.lock ./
COPY crates crates
COPY proto proto
COPY migrations migrations
COPY queries queries
COPY src src
COPY benches benches
COPY examples examples
RUN cargo build --release --locked --bin meshdeploy \
 && strip target/release/meshdeploy

FROM debian:bookworm-slim AS runtime
RUN apt-get update \
 && apt-get install -y --no-install-recommends ca-certificates curl \
 && rm -rf /var/lib/apt/lists/* \
 && useradd --system --uid 10001 --create-home --home-dir /var/lib/meshdeploy meshdeploy
COPY --from=build /src/target/release/meshdeploy /usr/local/bin/meshdeploy
COPY --from=build /src/examples /usr/share/meshdeploy/examples
USER 10001:10001
WORKDIR /var/lib/meshdeploy
# Listen on all interfaces inside the container; SQLite file in the home folder unless
# MESHDEPLOY_DATABASE points at PostgreSQL.
ENV MESHDEPLOY_HTTP=0.0.0.0:8080 \
    MESHDEPLOY_GRPC=0.0.0.0:50051 \
    MESHDEPLOY_DATABASE=sqlite:/var/lib/meshdeploy/meshdeploy.db \
    RUST_LOG=info
EXPOSE 8080 50051
HEALTHCHECK --interval=10s --timeout=3s --start-period=10s --retries=3 \
  CMD curl -fsS http://127.0.0.1:8080/healthz || exit 1
STOPSIGNAL SIGTERM
ENTRYPOINT ["/usr/local/bin/meshdeploy"]
CMD ["serve"]
