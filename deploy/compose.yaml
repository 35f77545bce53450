# PostgreSQL plus two meshdeploy instances sharing it (queue, job store, result cache).
#   docker compose -f deploy/compose.yaml up --build
# Instance A: http://localhost:8081 (gRPC localhost:50061); B: http://localhost:8082
# (gRPC localhost:50062). Submit to either; any instance streams any job.
name: meshdeploy

x-meshdeploy: &meshdeploy
  build:
    context: ..
    dockerfile: deploy/Dockerfile
  image: meshdeploy:latest
  restart: unless-stopped
  depends_on:
    postgres:
      condition: service_healthy
  environment:
    MESHDEPLOY_DATABASE: postgres://meshdeploy:meshdeploy@postgres:5432/meshdeploy
    MESHDEPLOY_HTTP: 0.0.0.0:8080
    MESHDEPLOY_GRPC: 0.0.0.0:50051
    MESHDEPLOY_WORKERS: "2"
    RUST_LOG: info
  stop_grace_period: 60s

services:
  postgres:
    image: postgres:16
    restart: unless-stopped
    environment:
      POSTGRES_USER: meshdeploy
      POSTGRES_PASSWORD: meshdeploy
      POSTGRES_DB: meshdeploy
    volumes:
      - pgdata:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U meshdeploy -d meshdeploy"]
      interval: 5s
      timeout: 3s
      retries: 20

  meshdeploy-a:
    <<: *meshdeploy
    ports:
      - "8081:8080"
      - "50061:50051"

  meshdeploy-b:
    <<: *meshdeploy
    ports:
      - "8082:8080"
      - "50062:50051"

volumes:
  pgdata: {}
