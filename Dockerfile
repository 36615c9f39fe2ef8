# Flapscope: one image for the API (`flapscope serve`) and the workers (`flapscope worker`).
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    PIP_NO_CACHE_DIR=1 \
    FLAPSCOPE_HOME=/data

WORKDIR /app

# Exact versions first, in their own layer, so code changes do not reinstall them.
COPY requirements.lock ./
RUN pip install -r requirements.lock

COPY pyproject.toml README.md ./
COPY flapscope ./flapscope
COPY backend ./backend
COPY workers ./workers
COPY migrations ./migrations
COPY frontend ./frontend
# Every path compose mounts a volume at exists in the image, owned by the app user: Docker
# would otherwise create it root-owned and the app (uid 1000) could not write uploads.
RUN pip install --no-deps --no-build-isolation -e . \
    && useradd --create-home --uid 1000 flapscope \
    && mkdir -p /data/storage && chown -R flapscope:flapscope /data

USER flapscope
VOLUME ["/data"]
EXPOSE 8000
CMD ["flapscope", "serve", "--host", "0.0.0.0", "--port", "8000"]
