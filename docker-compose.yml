# Flapscope's deployment: the API, workers (`docker compose up --scale worker=4`), Redis as
# the broker and PostgreSQL as the database. Raw uploads and images live in the `storage`
# volume, shared by the API and every worker (or set FLAPSCOPE_STORAGE_URL to an object
# store's fsspec URL, e.g. s3://bucket/flapscope, and drop the volume).
x-flapscope-env: &flapscope-env
  FLAPSCOPE_ENVIRONMENT: production
  FLAPSCOPE_DATABASE_URL: postgresql+psycopg://flapscope:flapscope@postgres:5432/flapscope
  FLAPSCOPE_BROKER_URL: redis://redis:6379/0
  FLAPSCOPE_STORAGE_URL: /data/storage
  FLAPSCOPE_READS_NEED_TOKEN: "false"

services:
  api:
    build: .
    image: flapscope:latest
    command: ["flapscope", "serve", "--host", "0.0.0.0", "--port", "8000"]
    environment: *flapscope-env
    ports:
      - "8000:8000"
    volumes:
      - storage:/data/storage
    depends_on:
      postgres:
        condition: service_healthy
      redis:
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
    volumes:
      - storage:/data/storage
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
  storage:
  redis:
  postgres:
