# Flapscope's deployment: the API, workers (`docker compose up --scale worker=4`), Redis as
# the broker, PostgreSQL as the database and MinIO as the object store that holds the raw
# uploads and images: the API and every worker, on this machine or another, read and write the
# same bucket (s3://flapscope/raw; `flapscope serve` makes the bucket at start if it is missing).
# For AWS S3 instead, set FLAPSCOPE_STORAGE_URL to s3://your-bucket/prefix, drop
# FLAPSCOPE_STORAGE_OPTIONS' endpoint_url and give the AWS credentials. MINIO_ROOT_USER and
# MINIO_ROOT_PASSWORD (from the environment or an .env file beside this one) replace the defaults.
x-flapscope-env: &flapscope-env
  FLAPSCOPE_ENVIRONMENT: production
  FLAPSCOPE_DATABASE_URL: postgresql+psycopg://flapscope:flapscope@postgres:5432/flapscope
  FLAPSCOPE_BROKER_URL: redis://redis:6379/0
  FLAPSCOPE_STORAGE_URL: s3://flapscope/raw
  FLAPSCOPE_STORAGE_OPTIONS: '{"endpoint_url": "http://minio:9000"}'
  FLAPSCOPE_READS_NEED_TOKEN: "false"
  # s3fs (botocore) reads the object store's credentials from these.
  AWS_ACCESS_KEY_ID: ${MINIO_ROOT_USER:-flapscope}
  AWS_SECRET_ACCESS_KEY: ${MINIO_ROOT_PASSWORD:-flapscope-secret}
  AWS_DEFAULT_REGION: us-east-1

services:
  api:
    build: .
    image: flapscope:latest
    command: ["flapscope", "serve", "--host", "0.0.0.0", "--port", "8000"]
    environment: *flapscope-env
    ports:
      - "8000:8000"
    depends_on:
      postgres:
        condition: service_healthy
      redis:
        condition: service_healthy
      minio:
        condition: service_healthy
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/api/v1/health', timeout=3)"]
      interval: 10s
      timeout: 5s
      retries: 5
      start_period: 20s
    restart: unless-stopped

  worker:
    image: flapscope:latest
    command: ["flapscope", "worker", "--loglevel", "info"]
    environment: *flapscope-env
    depends_on:
      api:
        condition: service_healthy
    healthcheck:
      test: ["CMD-SHELL", "celery -A workers.celery_app inspect ping -d celery@$$HOSTNAME --timeout 5 || exit 1"]
      interval: 30s
      timeout: 10s
      retries: 3
      start_period: 20s
    restart: unless-stopped

  minio:
    image: minio/minio:latest
    command: ["server", "/data", "--address", ":9000", "--console-address", ":9001"]
    environment:
      MINIO_ROOT_USER: ${MINIO_ROOT_USER:-flapscope}
      MINIO_ROOT_PASSWORD: ${MINIO_ROOT_PASSWORD:-flapscope-secret}
    ports:
      - "9001:9001"
    volumes:
      - minio:/data
    healthcheck:
      test: ["CMD", "mc", "ready", "local"]
      interval: 5s
      timeout: 5s
      retries: 10

  redis:
    image: redis:7-alpine
    command: ["redis-server", "--appendonly", "yes"]
    volumes:
      - redis:/data
    healthcheck:
      test: ["CMD", "redis-cli", "ping"]
      interval: 5s
      timeout: 3s
      retries: 10
    restart: unless-stopped

  postgres:
    image: postgres:16-alpine
    environment:
      POSTGRES_USER: flapscope
      POSTGRES_PASSWORD: flapscope
      POSTGRES_DB: flapscope
    volumes:
      - postgres:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U flapscope -d flapscope"]
      interval: 5s
      timeout: 3s
      retries: 10
    restart: unless-stopped

volumes:
  minio:
  redis:
  postgres:
