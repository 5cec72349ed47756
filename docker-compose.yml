# Lineup on several processes / machines: Redis (AOF), the API, N workers, MinIO.
#
#   export LINEUP_API_KEYS="$(python3 -c "import secrets; print('lk_' + secrets.token_urlsafe(32))")=tenant-a"
#   docker compose up -d --build                  # API on http://127.0.0.1:8000
#   docker compose up -d --scale worker=4         # more workers (default: deploy.replicas)
#   docker compose config -q                      # checked in CI
#
# Artifacts (meshes, bases, results) live in MinIO through s3fs (the `[s3]` extra):
# LINEUP_STORE_URL=s3://lineup/artifacts, endpoint and keys from FSSPEC_S3_* / AWS_*.
# Job records, the broker and Celery's results are in Redis, persisted with AOF.
# LINEUP_API_KEYS is required (compose refuses to start without it): comma-separated
# key=tenant pairs, keys of at least 16 characters, e.g.
# "lk_3Jq9dXo2cV7tLm4pRw8s=tenant-a,lk_Z6nB1yHk5gQe0uFa9jTc=tenant-b" (examples: make
# your own). Set it and the MinIO credentials in the environment or an .env file next
# to this one; the MinIO defaults are for a local try. The API (8000) and MinIO's
# console (9001) are published on 127.0.0.1 only; LINEUP_BIND=0.0.0.0 publishes them
# on every interface (put TLS in front first).

x-lineup-env: &lineup-env
  LINEUP_REDIS_URL: redis://redis:6379/0
  LINEUP_STORE_URL: s3://lineup/artifacts
  LINEUP_API_KEYS: ${LINEUP_API_KEYS:?set LINEUP_API_KEYS, e.g. LINEUP_API_KEYS=lk_3Jq9dXo2cV7tLm4pRw8s=tenant-a (keys of at least 16 characters)}
  LINEUP_LOG_LEVEL: ${LINEUP_LOG_LEVEL:-INFO}
  LINEUP_LOG_FORMAT: json
  # a job may run up to task_time_limit; an unacknowledged task of a dead worker is
  # redelivered visibility_timeout after it was taken (must exceed the time limit)
  LINEUP_TASK_SOFT_TIME_LIMIT: "3300"
  LINEUP_TASK_TIME_LIMIT: "3600"
  LINEUP_VISIBILITY_TIMEOUT: "4200"
  LINEUP_UNACKED_RESTORE_INTERVAL: "30"
  LINEUP_MAX_ATTEMPTS: "3"
  FSSPEC_S3_ENDPOINT_URL: http://minio:9000
  AWS_ACCESS_KEY_ID: ${MINIO_ROOT_USER:-lineup}
  AWS_SECRET_ACCESS_KEY: ${MINIO_ROOT_PASSWORD:-lineup-secret}
  AWS_DEFAULT_REGION: us-east-1

services:
  redis:
    image: redis:7.4-alpine
    command: ["redis-server", "--appendonly", "yes", "--appendfsync", "everysec", "--save", ""]
    volumes:
      - redis-data:/data
    healthcheck:
      test: ["CMD", "redis-cli", "ping"]
      interval: 5s
      timeout: 3s
      retries: 20
    restart: unless-stopped

  minio:
    image: minio/minio:RELEASE.2024-12-18T13-15-44Z
    command: ["server", "/data", "--console-address", ":9001"]
    environment:
      MINIO_ROOT_USER: ${MINIO_ROOT_USER:-lineup}
      MINIO_ROOT_PASSWORD: ${MINIO_ROOT_PASSWORD:-lineup-secret}
    volumes:
      - minio-data:/data
    ports:
      - "${LINEUP_BIND:-127.0.0.1}:9001:9001"
    healthcheck:
      test: ["CMD", "mc", "ready", "local"]
      interval: 5s
      timeout: 5s
      retries: 20
    restart: unless-stopped

  # one-shot: create the bucket, then exit 0 (the API and workers wait for it)
  createbucket:
    image: minio/mc:RELEASE.2024-11-21T17-21-54Z
    depends_on:
      minio:
        condition: service_healthy
    environment:
      MINIO_ROOT_USER: ${MINIO_ROOT_USER:-lineup}
      MINIO_ROOT_PASSWORD: ${MINIO_ROOT_PASSWORD:-lineup-secret}
    entrypoint: ["/bin/sh", "-c"]
    command:
      - >-
        mc alias set local http://minio:9000 "$$MINIO_ROOT_USER" "$$MINIO_ROOT_PASSWORD" &&
        mc mb --ignore-existing local/lineup
    restart: "no"

  api:
    build: .
    image: lineup:latest
    command: ["lineup", "api", "--host", "0.0.0.0", "--port", "8000"]
    environment: *lineup-env
    ports:
      - "${LINEUP_BIND:-127.0.0.1}:8000:8000"
    depends_on:
      redis:
        condition: service_healthy
      createbucket:
        condition: service_completed_successfully
    healthcheck:
      test: ["CMD", "python", "-c",
             "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/readyz')"]
      interval: 10s
      timeout: 5s
      retries: 10
    restart: unless-stopped

  worker:
    build: .
    image: lineup:latest
    command: ["lineup", "worker", "--concurrency", "1"]
    environment: *lineup-env
    depends_on:
      redis:
        condition: service_healthy
      createbucket:
        condition: service_completed_successfully
    deploy:
      replicas: 2
    # SIGTERM is a warm shutdown: the current job finishes first (if it does not, the
    # job is redelivered to another worker after the visibility timeout)
    stop_grace_period: 5m
    restart: unless-stopped

volumes:
  redis-data:
  minio-data:
