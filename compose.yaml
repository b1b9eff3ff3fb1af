# recmv past one machine, on one Docker host: PostgreSQL (the shared queue), MinIO (an S3-compatible object
# store for captures, artifacts and checkpoints), one API process and two worker processes from the
# Dockerfile's image. Put API keys in ./api-keys first (lines of `KEY TENANT`; see README, "The service"),
# then `docker compose up --build`; the API answers on localhost:8080. More workers: `--scale worker=N`.
x-recmv: &recmv
  build: .
  image: recmv
  restart: unless-stopped
  depends_on:
    postgres: { condition: service_healthy }
    bucket: { condition: service_completed_successfully }
  secrets: [recmv-api-keys]
  environment:
    RECMV_DATABASE_URL: postgres://recmv:recmv@postgres:5432/recmv
    RECMV_OBJECT_STORE: s3://recmv/objects
    # The S3 client's settings, as the AWS SDKs read them.
    AWS_ENDPOINT: http://minio:9000
    AWS_ALLOW_HTTP: "true"
    AWS_REGION: us-east-1
    AWS_ACCESS_KEY_ID: recmv
    AWS_SECRET_ACCESS_KEY: recmv-secret
    RUST_LOG: info

services:
  postgres:
    image: postgres:15
    environment:
      POSTGRES_USER: recmv
      POSTGRES_PASSWORD: recmv
      POSTGRES_DB: recmv
    volumes: [postgres:/var/lib/postgresql/data]
    healthcheck:
      test: ["CMD", "pg_isready", "-U", "recmv", "-d", "recmv"]
      interval: 2s
      retries: 30

  minio:
    image: minio/minio
    command: ["server", "/data"]
    environment:
      MINIO_ROOT_USER: recmv
      MINIO_ROOT_PASSWORD: recmv-secret
    volumes: [minio:/data]
    healthcheck:
      test: ["CMD", "mc", "ready", "local"]
      interval: 2s
      retries: 30

  # Creates the bucket once, then exits.
  bucket:
    image: minio/mc
    depends_on:
      minio: { condition: service_healthy }
    entrypoint: ["/bin/sh", "-c"]
    command: ["mc alias set s3 http://minio:9000 recmv recmv-secret && mc mb --ignore-existing s3/recmv"]

  # Uploads, jobs, events and downloads, from the shared database and bucket; runs no job itself.
  # Its thread budget is the largest `threads` a job may ask for: what one worker host has.
  api:
    <<: *recmv
    command: ["serve", "--role", "api", "--total-threads", "2"]
    ports: ["8080:8080"]

  # Claims and runs jobs on its own thread budget; serves only health, readiness and metrics.
  worker:
    <<: *recmv
    command: ["serve", "--role", "worker", "--workers", "1", "--total-threads", "2"]
    deploy:
      replicas: 2

secrets:
  recmv-api-keys:
    file: ./api-keys

volumes:
  postgres:
  minio:
