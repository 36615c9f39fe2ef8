"""One validated settings object for the API, the workers and the commands.

Every value comes from a ``FLAPSCOPE_*`` environment variable or the ``.env`` file of the
current folder; defaults give the embedded setup (SQLite, a broker that needs no server,
a storage folder), all under ``var/`` of ``FLAPSCOPE_HOME`` (default: the current folder).
Settings that could not work (an in-memory database the workers cannot see, a broker that
does not cross processes, limits that are not positive) are refused at start with a message
that says which variable to change.
"""

from __future__ import annotations

import functools
from pathlib import Path
from typing import Any, Literal

from pydantic import Field, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

MiB = 1024 * 1024
GiB = 1024 * MiB


class Settings(BaseSettings):
    """The platform's configuration (``FLAPSCOPE_`` + the upper-case field name)."""

    model_config = SettingsConfigDict(env_prefix="FLAPSCOPE_", env_file=".env", extra="ignore")

    home: Path = Field(default=Path("."), description="folder that holds var/ (database, broker, storage)")
    environment: Literal["development", "production"] = "development"
    database_url: str = Field(default="", description="SQLAlchemy URL; default sqlite under var/")
    broker_url: str = Field(
        default="", description="Celery broker URL; default: filesystem broker under var/"
    )
    storage_url: str = Field(default="", description="fsspec URL or folder; default var/storage")
    storage_options: dict[str, Any] = Field(
        default_factory=dict,
        description="options of the storage URL's fsspec filesystem, as JSON: for s3:// "
        '{"endpoint_url": "http://minio:9000"} (credentials from AWS_ACCESS_KEY_ID and '
        'AWS_SECRET_ACCESS_KEY, or "key" and "secret" here)',
    )
    queue: str = Field(default="flapscope", description="Celery queue the API sends to and workers read")
    reads_need_token: bool = False

    # Uploads: every limit refuses the whole upload with a 4xx that names it.
    max_upload_bytes: int = Field(default=4 * GiB, gt=0)
    max_zip_entries: int = Field(default=200_000, gt=0)
    max_entry_bytes: int = Field(default=512 * MiB, gt=0)
    max_uncompressed_bytes: int = Field(default=32 * GiB, gt=0)
    max_compression_ratio: float = Field(default=200.0, ge=1.0)
    # Entries smaller than this are not checked for their ratio: a small JSON file may
    # compress 1000 to 1, and cannot blow up memory.
    ratio_check_min_bytes: int = Field(default=1 * MiB, ge=0)
    max_frame_bytes: int = Field(default=256 * MiB, gt=0)
    # Resumable uploads (POST /api/v1/uploads): parts kept in the storage, never in memory.
    resumable_part_bytes: int = Field(
        default=16 * MiB, ge=1, description="the part size a resumable upload asks for"
    )
    max_resumable_upload_bytes: int = Field(
        default=1024 * GiB, gt=0, description="the largest resumable upload"
    )
    max_revolution: int = Field(default=1_000_000, gt=0)
    # Live streams (POST /api/v1/sessions/{id}/measurements): a batch of measured pairs.
    max_measurements: int = Field(default=500, gt=0, description="measured pairs one request may carry")
    max_measurements_bytes: int = Field(default=16 * MiB, gt=0, description="one measurements body")
    max_crop_bytes: int = Field(default=64 * 1024, gt=0, description="one audit crop, PNG as sent")
    max_crop_pixels: int = Field(default=128 * 128, gt=0, description="one audit crop's width x height")
    max_crops_per_frame: int = Field(default=32, gt=0, description="audit crops one pair may carry")
    live_revolutions: int = Field(default=20, gt=0, description="revolutions GET .../live gives at most")
    # Memory bounded by settings, not by input: an image's header is read before it is decoded,
    # and one with more pixels than this is refused (16 MP: 4096 x 4096; 32 MB decoded at 16 bits).
    max_image_pixels: int = Field(default=16 * 1024 * 1024, gt=0)
    max_image_bytes: int = Field(default=64 * MiB, gt=0, description="one image file, as stored")
    max_json_bytes: int = Field(
        default=32 * MiB, gt=0, description="one JSON file or body (session.json ...)"
    )
    max_session_frames: int = Field(default=100_000, gt=0, description="frames one session may have")
    # Upload bodies are written here as they arrive, checked from here, and removed after.
    spool_dir: Path | None = Field(default=None, description="default var/spool")

    # Reads under load: the API's database connections, kept open (its threads wait for one).
    db_pool_size: int = Field(default=12, gt=0, le=200, description="the API's database connections")
    # The worker's niceness (added to its own, 0 to 19): on a machine it shares with the API,
    # the API's reads stay quick while frames are measured.
    worker_nice: int = Field(default=10, ge=0, le=19, description="niceness the worker adds to its own")
    # Identical GETs share one answer while it is made (backend/readshare.py), up to this size.
    read_share: bool = Field(default=True, description="share identical GETs' answers while they are made")
    read_share_max_bytes: int = Field(default=8 * MiB, gt=0, description="the largest answer shared")

    # Lists: a page without `limit` has the default size; a `limit` above the maximum is a 422.
    default_page_size: int = Field(default=100, gt=0, description="items a list route gives without ?limit=")
    max_page_size: int = Field(default=1000, gt=0, description="the largest ?limit= a list route takes")

    # Processing.
    chunk_frames: int = Field(default=50, gt=0, description="frames per detection task")
    provisional_every_revolutions: int = Field(default=1, gt=0)
    # Transient errors (database or storage unreachable) are retried with a backoff doubling from
    # 1 s up to its cap: 8 retries span about three minutes of outage.
    task_max_retries: int = Field(default=8, ge=0)
    task_retry_backoff_max_s: int = Field(default=60, gt=0)
    broker_polling_interval_s: float = Field(default=0.2, gt=0.0)

    # Faults: nothing in flight is lost for good (docs/platform.md, "Faults and recovery").
    # A task in progress touches its job this often, so that a job not heard from is known dead.
    job_heartbeat_s: float = Field(default=10.0, gt=0.0)
    # A queued or running job not heard from for this long is stalled: the workers' sweep sends
    # again what its state implies unless the broker still holds a message of it, and
    # POST /api/v1/jobs/{id}/retry restarts it.
    stalled_job_after_s: float = Field(default=40.0, gt=0.0)
    # How often each `flapscope worker` sweeps for stalled jobs.
    reconcile_every_s: float = Field(default=10.0, gt=0.0)
    # How long Redis keeps a message delivered to a worker that never acknowledged it before it
    # gives it to another: longer than the longest task (a calibration solve, a session's fit).
    visibility_timeout_s: int = Field(default=900, gt=0)
    # How long the API waits for the broker and the database when it checks them (/health, writes).
    dependency_timeout_s: float = Field(default=1.0, gt=0.0)
    # `flapscope worker` on SIGTERM/SIGHUP: running tasks get this long to finish, then are
    # given back to the broker, and the worker is gone within 10 s.
    worker_stop_grace_s: float = Field(default=3.0, ge=0.0, le=7.0)

    @model_validator(mode="after")
    def _refuse_unsafe(self) -> Settings:
        problems: list[str] = []
        db = self.resolved_database_url
        if db.startswith("sqlite") and (":memory:" in db or db.rstrip("/") in ("sqlite:", "sqlite://")):
            problems.append(
                "FLAPSCOPE_DATABASE_URL: an in-memory SQLite database is private to one process; "
                "the workers could not see it. Use a file (sqlite:///var/flapscope.db) or PostgreSQL."
            )
        broker = self.resolved_broker_url
        if broker.startswith(("memory://", "cache+memory")):
            problems.append(
                "FLAPSCOPE_BROKER_URL: the memory transport does not cross processes, so no worker "
                "would ever see a task. Use redis://... or leave it unset for the filesystem broker."
            )
        if self.storage_url.startswith("memory:"):
            problems.append(
                "FLAPSCOPE_STORAGE_URL: memory:// storage lives in one process; the workers could not "
                "read what the API stored. Use a folder or an object store (s3://bucket/prefix)."
            )
        if self.default_page_size > self.max_page_size:
            problems.append("FLAPSCOPE_DEFAULT_PAGE_SIZE must not exceed FLAPSCOPE_MAX_PAGE_SIZE")
        if self.job_heartbeat_s * 2 > self.stalled_job_after_s:
            problems.append(
                "FLAPSCOPE_STALLED_JOB_AFTER_S must be at least twice FLAPSCOPE_JOB_HEARTBEAT_S, "
                "or a live job could be taken for a dead one"
            )
        if self.visibility_timeout_s <= max(self.stalled_job_after_s, self.task_retry_backoff_max_s):
            problems.append(
                "FLAPSCOPE_VISIBILITY_TIMEOUT_S must exceed FLAPSCOPE_STALLED_JOB_AFTER_S and "
                "FLAPSCOPE_TASK_RETRY_BACKOFF_MAX_S (a retry waiting its turn would be delivered twice)"
            )
        if self.max_entry_bytes > self.max_uncompressed_bytes:
            problems.append("FLAPSCOPE_MAX_ENTRY_BYTES must not exceed FLAPSCOPE_MAX_UNCOMPRESSED_BYTES")
        if self.environment == "production" and db.startswith("sqlite"):
            problems.append(
                "FLAPSCOPE_DATABASE_URL: production with SQLite; set a PostgreSQL URL "
                "(postgresql+psycopg://user@host:5432/flapscope) or FLAPSCOPE_ENVIRONMENT=development."
            )
        if self.environment == "production" and broker.startswith("filesystem"):
            problems.append(
                "FLAPSCOPE_BROKER_URL: production with the filesystem broker, which only serves "
                "workers on this machine; set redis://host:6379/0."
            )
        if problems:
            raise ValueError("unsafe settings:\n  " + "\n  ".join(problems))
        return self

    @property
    def var_dir(self) -> Path:
        return (self.home / "var").resolve()

    @property
    def resolved_database_url(self) -> str:
        return self.database_url or f"sqlite:///{self.var_dir / 'flapscope.db'}"

    @property
    def resolved_broker_url(self) -> str:
        return self.broker_url or "filesystem://"

    @property
    def resolved_storage_url(self) -> str:
        return self.storage_url or str(self.var_dir / "storage")

    @property
    def resolved_spool_dir(self) -> Path:
        return (self.spool_dir or self.var_dir / "spool").resolve()

    @property
    def broker_folder(self) -> Path:
        return self.var_dir / "broker"

    def broker_transport_options(self) -> dict[str, Any]:
        """Kombu transport options: the folders of the filesystem broker, or the visibility timeout."""
        if not self.resolved_broker_url.startswith("filesystem"):
            return {"visibility_timeout": self.visibility_timeout_s}
        queue = self.broker_folder / "queue"
        processed = self.broker_folder / "processed"
        # One folder both ways: what the API writes is what the worker reads.
        return {
            "data_folder_in": str(queue),
            "data_folder_out": str(queue),
            "processed_folder": str(processed),
            # Exchange tables too, or kombu writes them to ./control in the working directory.
            "control_folder": str(self.broker_folder / "control"),
            "store_processed": False,
            "polling_interval": self.broker_polling_interval_s,
        }

    def ensure_broker_folders(self) -> None:
        """Create the filesystem broker's folders (before a worker or a producer uses them)."""
        for key in ("data_folder_in", "processed_folder", "control_folder"):
            folder = self.broker_transport_options().get(key)
            if folder:
                Path(folder).mkdir(parents=True, exist_ok=True)


@functools.lru_cache(maxsize=1)
def get_settings() -> Settings:
    """The settings of this process, read once from the environment and ``.env``."""
    return Settings()
