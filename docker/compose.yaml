# The scaled-out deployment on one host: API, a CPU worker, PostgreSQL, Redis and MinIO (S3).
# Configured only through environment variables (defaults below; override them in the shell or
# an .env file):   docker compose -f docker/compose.yaml up --build
name: scar3d

x-scar3d-env: &scar3d-env
  SCAR3D_EXECUTOR: celery
  SCAR3D_DATABASE_URL: postgresql+psycopg://scar3d:${POSTGRES_PASSWORD:-scar3d}@postgres:5432/scar3d
  SCAR3D_BROKER_URL: redis://redis:6379/0
  SCAR3D_STORAGE_URL: s3://${SCAR3D_BUCKET:-scar3d}/artifacts
  SCAR3D_STORAGE_OPTIONS: >-
    {"key": "${MINIO_ROOT_USER:-scar3d}", "secret": "${MINIO_ROOT_PASSWORD:-scar3d-secret}",
    "client_kwargs": {"endpoint_url": "http://minio:9000", "region_name": "eu-west-1"}}
  SCAR3D_ADMIN_KEY: ${SCAR3D_ADMIN_KEY:?set SCAR3D_ADMIN_KEY}

services:
  postgres:
    image: postgres:16
    environment:
      POSTGRES_USER: scar3d
      POSTGRES_PASSWORD: ${POSTGRES_PASSWORD:-scar3d}
      POSTGRES_DB: scar3d
    volumes: [postgres:/var/lib/postgresql/data]
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U scar3d"]
      interval: 5s
      retries: 20

  redis:
    image: redis:7
    command: ["redis-server", "--appendonly", "yes"]
    volumes: [redis:/data]
    healthcheck:
      test: ["CMD", "redis-cli", "ping"]
      interval: 5s
      retries: 20

  minio:
    image: minio/minio:latest
    command: ["server", "/data"]
    environment:
      MINIO_ROOT_USER: ${MINIO_ROOT_USER:-scar3d}
      MINIO_ROOT_PASSWORD: ${MINIO_ROOT_PASSWORD:-scar3d-secret}
    volumes: [minio:/data]
    healthcheck:
      test: ["CMD", "mc", "ready", "local"]
      interval: 5s
      retries: 20

  bucket:
    image: minio/mc:latest
    depends_on:
      minio: {condition: service_healthy}
    entrypoint: ["/bin/sh", "-c"]
    command:
      - mc alias set s3 http://minio:9000 "$$MINIO_ROOT_USER" "$$MINIO_ROOT_PASSWORD" && mc mb -p s3/$${SCAR3D_BUCKET}
    environment:
      MINIO_ROOT_USER: ${MINIO_ROOT_USER:-scar3d}
      MINIO_ROOT_PASSWORD: ${MINIO_ROOT_PASSWORD:-scar3d-secret}
      SCAR3D_BUCKET: ${SCAR3D_BUCKET:-scar3d}

  migrate:
    build: {context: .., dockerfile: docker/Dockerfile}
    image: scar3d:cpu
    command: ["scar3d", "db", "upgrade"]
    environment: *scar3d-env
    depends_on:
      postgres: {condition: service_healthy}
    restart: "no"

  api:
    image: scar3d:cpu
    command: ["scar3d", "serve", "--host", "0.0.0.0", "--port", "8000"]
    environment: *scar3d-env
    ports: ["${SCAR3D_PORT:-8000}:8000"]
    depends_on:
      migrate: {condition: service_completed_successfully}
      redis: {condition: service_healthy}
      bucket: {condition: service_completed_successfully}
    healthcheck:
      test: ["CMD", "curl", "-fsS", "http://127.0.0.1:8000/v1/readyz"]
      interval: 10s
      retries: 10

  worker:
    image: scar3d:cpu
    command: ["scar3d", "worker", "--concurrency", "1"]
    environment: *scar3d-env
    depends_on:
      migrate: {condition: service_completed_successfully}
      redis: {condition: service_healthy}
      bucket: {condition: service_completed_successfully}
    healthcheck:
      test: ["CMD-SHELL", "pgrep -f 'scar3d worker' > /dev/null"]
      interval: 30s
    deploy:
      replicas: ${WORKER_REPLICAS:-1}

volumes:
  postgres:
  redis:
  minio:
