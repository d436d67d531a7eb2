# A whole cluster on one Docker host: NATS, PostgreSQL, 2 sims, 2 edges and Prometheus.
#   docker compose -f deploy/compose.yaml up --build
# The edges answer on :8080/:50051 and :8081/:50052 (the same API as `rigstream serve`);
# the operator token is written by whichever process starts first on the empty store:
#   docker compose -f deploy/compose.yaml exec sim-1 cat /var/lib/rigstream/data/admin-token
name: rigstream

x-rigstream: &rigstream
  image: rigstream:0.1.0
  build:
    context: ..
    dockerfile: deploy/Dockerfile
  restart: on-failure
  environment: &env
    RIGSTREAM_NATS: nats://nats:4222
    RIGSTREAM_STORE_URL: host=postgres user=rigstream password=rigstream dbname=rigstream
    RIGSTREAM_NO_DEMO: "true"
  depends_on:
    nats:
      condition: service_started
    postgres:
      condition: service_healthy

services:
  nats:
    image: nats:2.10-alpine
    # Reached by the sims and edges on the compose network only: the bus has no login, so
    # it is not published on the host.
    command: ["--name", "nats", "-m", "8222"]

  postgres:
    image: postgres:15-bookworm
    environment:
      POSTGRES_USER: rigstream
      POSTGRES_PASSWORD: rigstream
      POSTGRES_DB: rigstream
    volumes: ["pgdata:/var/lib/postgresql/data"]
    healthcheck:
      test: ["CMD", "pg_isready", "-U", "rigstream"]
      interval: 2s
      timeout: 2s
      retries: 30

  sim-1:
    <<: *rigstream
    command: ["sim", "--name", "sim-1"]
    volumes: ["sim1:/var/lib/rigstream/data"]

  sim-2:
    <<: *rigstream
    command: ["sim", "--name", "sim-2"]
    volumes: ["sim2:/var/lib/rigstream/data"]

  edge-1:
    <<: *rigstream
    command: ["edge", "--name", "edge-1"]
    environment:
      <<: *env
      RIGSTREAM_ALLOWED_ORIGINS: "*"
    ports: ["8080:8080", "50051:50051"]

  edge-2:
    <<: *rigstream
    command: ["edge", "--name", "edge-2"]
    environment:
      <<: *env
      RIGSTREAM_ALLOWED_ORIGINS: "*"
    ports: ["8081:8080", "50052:50051"]

  prometheus:
    image: prom/prometheus:v2.53.0
    volumes: ["./prometheus.yml:/etc/prometheus/prometheus.yml:ro"]
    ports: ["9090:9090"]

volumes:
  pgdata: {}
  sim1: {}
  sim2: {}
