"""docker-compose.yml and the Dockerfile, checked against the code they run, with no docker
engine or client (there is none here, nor in CI): the compose file's structure as `docker
compose config` would check it, its settings as the platform reads them, its commands as the
`flapscope` command parses them, its health checks against the routes and the Celery app they
probe, and the image's files against what the app reads at run time."""

from __future__ import annotations

import json
import os
import re
import shlex
import tomllib
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

import pytest
import yaml
from support.platform import make_api

from backend.settings import Settings
from backend.storage import Storage
from flapscope.cli import build_parser
from workers.celery_app import create_celery

ROOT = Path(__file__).resolve().parents[3]

# The Compose specification's keys that this file may use (compose-spec.io, service and top level).
TOP_LEVEL = {"name", "services", "volumes", "networks", "configs", "secrets"}
SERVICE_KEYS = {
    "build", "image", "command", "entrypoint", "environment", "env_file", "ports", "expose",
    "volumes", "depends_on", "healthcheck", "restart", "deploy", "networks", "labels", "user",
    "working_dir", "logging", "stop_signal", "stop_grace_period", "init", "profiles", "secrets",
    "configs", "ulimits", "shm_size", "tmpfs", "extra_hosts", "hostname", "container_name",
}  # fmt: skip
HEALTHCHECK_KEYS = {"test", "interval", "timeout", "retries", "start_period", "start_interval", "disable"}
CONDITIONS = {"service_started", "service_healthy", "service_completed_successfully"}
DURATION = re.compile(r"^(\d+(\.\d+)?(us|ms|s|m|h))+$")


def compose() -> dict[str, Any]:
    return dict(yaml.safe_load((ROOT / "docker-compose.yml").read_text()))


def dockerfile() -> list[str]:
    """The Dockerfile's instructions, continuation lines joined."""
    text = (ROOT / "Dockerfile").read_text().replace("\\\n", " ")
    return [line.strip() for line in text.splitlines() if line.strip() and not line.strip().startswith("#")]


def instruction(name: str) -> list[str]:
    return [line.split(None, 1)[1] for line in dockerfile() if line.split(None, 1)[0] == name]


def settings_of_compose(monkeypatch: pytest.MonkeyPatch, service: str) -> Settings:
    """The settings a container of ``service`` runs with: the image's ENV, then compose's."""
    env = dict(re.findall(r"(\w+)=(\S+)", " ".join(instruction("ENV"))))
    env.update({k: str(v) for k, v in compose()["services"][service]["environment"].items()})
    for key in [k for k in os.environ if k.startswith("FLAPSCOPE_")]:
        monkeypatch.delenv(key)
    for key, value in env.items():
        monkeypatch.setenv(key, value)
    return Settings(_env_file=None)  # type: ignore[call-arg]


def test_the_compose_file_keeps_to_the_compose_specification() -> None:
    spec = compose()
    assert set(spec) - TOP_LEVEL <= {k for k in spec if k.startswith("x-")}, set(spec)
    services = spec["services"]
    declared = set(spec["volumes"])
    for name, service in services.items():
        assert set(service) <= SERVICE_KEYS, (name, set(service) - SERVICE_KEYS)
        assert "image" in service or "build" in service, name
        for volume in service.get("volumes", []):
            source = volume.split(":", 1)[0]
            assert source.startswith(("/", ".")) or source in declared, (name, volume)
        for dependency, how in service.get("depends_on", {}).items():
            assert dependency in services and how["condition"] in CONDITIONS, (name, dependency)
            if how["condition"] == "service_healthy":
                assert "healthcheck" in services[dependency], (name, dependency)
        check = service["healthcheck"]
        assert set(check) <= HEALTHCHECK_KEYS, name
        assert check["test"][0] in ("CMD", "CMD-SHELL", "NONE"), name
        for key in ("interval", "timeout", "start_period"):
            assert key not in check or DURATION.match(check[key]), (name, key)
        assert int(check["retries"]) > 0, name
    for name, volume in spec["volumes"].items():
        assert volume is None or isinstance(volume, dict), name


def test_compose_has_the_five_services_with_health_checks_and_volumes() -> None:
    spec = compose()
    assert set(spec["services"]) == {"api", "worker", "minio", "redis", "postgres"}
    for name, service in spec["services"].items():
        assert service["healthcheck"]["test"], name
    assert set(spec["volumes"]) == {"minio", "redis", "postgres"}
    assert spec["services"]["minio"]["volumes"] == ["minio:/data"]
    # The API and the workers share the raw images through the object store, not a volume: a
    # worker on another machine reads what the API stored.
    assert "volumes" not in spec["services"]["api"] and "volumes" not in spec["services"]["worker"]
    assert spec["services"]["api"]["depends_on"]["minio"]["condition"] == "service_healthy"


def test_the_api_and_workers_run_on_one_valid_production_setting(monkeypatch: pytest.MonkeyPatch) -> None:
    spec = compose()
    services = spec["services"]
    api_env, worker_env = services["api"]["environment"], services["worker"]["environment"]
    assert api_env == worker_env
    # Every variable is one the settings read (a misspelt one would be ignored silently), or the
    # object store's credentials and region, which s3fs (botocore) reads.
    fields = {f"FLAPSCOPE_{name.upper()}" for name in Settings.model_fields}
    aws = {"AWS_ACCESS_KEY_ID", "AWS_SECRET_ACCESS_KEY", "AWS_DEFAULT_REGION"}
    assert set(api_env) - aws <= fields, set(api_env) - aws - fields
    settings = settings_of_compose(monkeypatch, "api")  # production refuses SQLite and the filesystem broker
    assert settings.environment == "production"
    db = urlsplit(settings.resolved_database_url)
    postgres = services["postgres"]["environment"]
    assert db.scheme == "postgresql+psycopg" and (db.hostname, db.port) == ("postgres", 5432)
    assert (db.username, db.password, db.path) == (
        postgres["POSTGRES_USER"],
        postgres["POSTGRES_PASSWORD"],
        f"/{postgres['POSTGRES_DB']}",
    )
    assert services["postgres"]["healthcheck"]["test"][1] == (
        f"pg_isready -U {postgres['POSTGRES_USER']} -d {postgres['POSTGRES_DB']}"
    )
    broker = urlsplit(settings.resolved_broker_url)
    assert (broker.scheme, broker.hostname, broker.port) == ("redis", "redis", 6379)
    # Uploads go to the MinIO service's bucket, with the credentials it was started with.
    storage = urlsplit(settings.resolved_storage_url)
    assert storage.scheme == "s3" and storage.hostname and storage.path.strip("/")
    minio = services["minio"]
    address = minio["command"][minio["command"].index("--address") + 1]
    endpoint = urlsplit(settings.storage_options["endpoint_url"])
    assert (endpoint.hostname, endpoint.port) == ("minio", int(address.rsplit(":", 1)[1]))
    assert api_env["AWS_ACCESS_KEY_ID"] == minio["environment"]["MINIO_ROOT_USER"]
    assert api_env["AWS_SECRET_ACCESS_KEY"] == minio["environment"]["MINIO_ROOT_PASSWORD"]
    fs = Storage(settings.resolved_storage_url, settings.storage_options).fs  # no request made yet
    assert type(fs).__name__ == "S3FileSystem" and fs.endpoint_url == settings.storage_options["endpoint_url"]


def test_the_api_serves_where_compose_publishes_and_checks_it(tmp_path: Path) -> None:
    api = compose()["services"]["api"]
    command = api["command"]
    assert command[0] == "flapscope"
    args = build_parser().parse_args(command[1:])
    assert args.command == "serve" and args.host == "0.0.0.0" and not args.no_migrate  # migrations at start
    (published,) = api["ports"]
    assert published.split(":")[-1] == str(args.port)
    # The image's default command is the same; it exposes the same port.
    assert [json.loads(cmd) for cmd in instruction("CMD")] == [command]
    assert instruction("EXPOSE") == [str(args.port)]
    check = " ".join(api["healthcheck"]["test"][1:])
    (url,) = re.findall(r"https?://[^'\"]+", check)
    probe = urlsplit(url)
    assert (probe.hostname, probe.port) == ("127.0.0.1", args.port)
    for api_client in make_api(tmp_path):
        r = api_client.client.get(probe.path)
        assert r.status_code == 200 and r.json()["status"] == "ok"


def test_workers_scale_and_their_health_check_can_reach_them(monkeypatch: pytest.MonkeyPatch) -> None:
    worker = compose()["services"]["worker"]
    # --scale needs no fixed container name and no host port.
    assert "container_name" not in worker and "ports" not in worker
    assert worker["depends_on"]["api"]["condition"] == "service_healthy"  # the API migrated first
    args = build_parser().parse_args(worker["command"][1:])
    assert worker["command"][0] == "flapscope" and args.command == "worker"
    # `celery inspect ping -d celery@$HOSTNAME`: the worker keeps Celery's default node name ...
    assert not args.hostname and "-n" not in args.celery_args and "--hostname" not in args.celery_args
    test = shlex.split(worker["healthcheck"]["test"][1].replace("$$", "$"))
    assert test[:5] == ["celery", "-A", "workers.celery_app", "inspect", "ping"]
    assert test[test.index("-d") + 1] == "celery@$HOSTNAME"
    # ... the app it names exists, and on compose's broker it answers remote control.
    import workers.celery_app

    assert workers.celery_app.app.main == "flapscope"
    celery = create_celery(settings_of_compose(monkeypatch, "worker"))
    assert celery.conf.worker_enable_remote_control is True
    assert celery.conf.broker_url == "redis://redis:6379/0"


def test_the_image_installs_from_the_lock_file_on_a_python_the_project_takes() -> None:
    lines = dockerfile()
    assert "COPY requirements.lock ./" in lines
    assert "RUN pip install -r requirements.lock" in lines
    assert any("pip install --no-deps --no-build-isolation -e ." in line for line in lines)
    (base,) = instruction("FROM")
    version = re.fullmatch(r"python:(\d+)\.(\d+)-slim", base)
    assert version is not None, base
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    minimum = re.fullmatch(r">=(\d+)\.(\d+)", project["requires-python"])
    assert minimum is not None
    assert (int(version[1]), int(version[2])) >= (int(minimum[1]), int(minimum[2]))


def test_the_image_holds_every_folder_the_app_reads_at_run_time() -> None:
    from backend.api.pages import FRONTEND
    from backend.migrate import MIGRATIONS

    copied = {line.split()[0].rstrip("/") for line in instruction("COPY") if line.split()[-1] != "./"}
    copied |= {name for line in instruction("COPY") if line.split()[-1] == "./" for name in line.split()[:-1]}
    packages = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"]["find"]
    needed = {p.rstrip("*") for p in packages["include"]} | {
        MIGRATIONS.relative_to(ROOT).as_posix(),
        FRONTEND.relative_to(ROOT).as_posix(),
        "pyproject.toml",
        "README.md",  # the project's readme, which `pip install -e .` reads
        "requirements.lock",
    }
    assert needed <= copied, needed - copied
    assert all((ROOT / path).exists() for path in copied)


def test_every_mounted_path_is_created_for_the_app_user_before_it_runs() -> None:
    # Docker creates a missing mount point root-owned; the app runs as uid 1000 and must write there.
    lines = dockerfile()
    user_at = next(i for i, line in enumerate(lines) if line.startswith("USER "))
    assert lines[user_at].split()[1] != "root"
    before_user = lines[:user_at]
    made = {
        path
        for line in before_user
        if "mkdir -p" in line and "chown" in line
        for path in line.split("mkdir -p", 1)[1].split("&&", 1)[0].split()
    }
    assert any("chown -R flapscope:flapscope /data" in line for line in before_user), (
        "the image gives /data (and all under it) to the app user"
    )
    mounts = {
        volume.split(":", 1)[1]
        for name in ("api", "worker")
        for volume in compose()["services"][name].get("volumes", [])
    }
    home = dict(re.findall(r"(\w+)=(\S+)", " ".join(instruction("ENV"))))["FLAPSCOPE_HOME"]
    assert home == "/data" and "/data/storage" in made  # var/ and a storage folder the app may write
    for mount in mounts:
        assert mount in made and mount.startswith(f"{home}/")
