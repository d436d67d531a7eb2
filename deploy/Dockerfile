# syntax=docker/dockerfile:1
# rigstream in one image for every role (`serve`, `sim`, `edge`), with the bundled assets
# and the browser viewer, running as a non-root user. Build from the repository root:
#
#   docker build -f deploy/Dockerfile -t rigstream:0.1.0 .
#   docker run --rm -p 8080:8080 -p 50051:50051 rigstream:0.1.0            # serve + demo
#   docker run --rm rigstream:0.1.0 sim --nats nats://nats:4222 --store-url postgres://…

# 1. The server binary.
FROM rust:1.95-bookworm AS server
WORKDIR /src
COPY Cargo.toml Cargo.lock rustfmt.toml clippy.toml ./
COPY server server
COPY fuzz fuzz
COPY proto proto
COPY shaders shaders
RUN cargo build --release --locked -p rigstream-cli \
 && strip target/release/rigstream

# 2. The browser viewer (three.js, vite), served at /viewer/.
FROM node:20-bookworm AS viewer
WORKDIR /src/clients/web
COPY clients/web/package.json clients/web/package-lock.json ./
RUN npm ci --no-audit --no-fund --loglevel=error
COPY clients/web/tsconfig.json clients/web/vite.config.ts ./
COPY clients/web/src src
COPY clients/web/viewer viewer
RUN npm run build:viewer

# 3. The runtime: the binary, its bundled files where it looks for them
#    (<bin>/../share/rigstream/), and nothing else.
FROM debian:bookworm-slim
RUN apt-get update \
 && apt-get install -y --no-install-recommends ca-certificates \
 && rm -rf /var/lib/apt/lists/* \
 && groupadd --system --gid 10001 rigstream \
 && useradd --system --uid 10001 --gid 10001 --home-dir /var/lib/rigstream --create-home rigstream
COPY --from=server /src/target/release/rigstream /usr/local/bin/rigstream
COPY assets /usr/local/share/rigstream/assets
COPY examples/ragdolls /usr/local/share/rigstream/examples/ragdolls
COPY --from=viewer /src/clients/web/dist/www /usr/local/share/rigstream/clients/web/dist/www
USER 10001:10001
WORKDIR /var/lib/rigstream
ENV RIGSTREAM_DATA_DIR=/var/lib/rigstream/data \
    RIGSTREAM_HTTP=0.0.0.0:8080 \
    RIGSTREAM_GRPC=0.0.0.0:50051 \
    RIGSTREAM_LOG_FORMAT=json
EXPOSE 8080 50051
ENTRYPOINT ["/usr/local/bin/rigstream"]
CMD ["serve"]
