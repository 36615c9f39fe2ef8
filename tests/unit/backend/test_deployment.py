"""docker-compose.yml and the Dockerfile: the deployment's structure, and `docker compose
config` where the docker client has the compose plugin (this machine's client has none
and no engine, so the structure is checked with PyYAML in every case)."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path
from typing import Any

import yaml

ROOT = Path(__file__).resolve().parents[3]


def compose() -> dict[str, Any]:
    return dict(yaml.safe_load((ROOT / "docker-compose.yml").read_text()))


def compose_plugin() -> bool:
    docker = shutil.which("docker")
    if docker is None:
        return False
    return subprocess.run([docker, "compose", "version"], capture_output=True).returncode == 0


def test_compose_config_is_valid_where_docker_compose_exists() -> None:
    if compose_plugin():
        r = subprocess.run(
            ["docker", "compose", "config", "--quiet"], cwd=ROOT, capture_output=True, text=True
        )
        assert r.returncode == 0, r.stderr
    # Always: the file parses, and every service names an image or a build and a command or default.
    spec = compose()
    for name, service in spec["services"].items():
        assert "image" in service or "build" in service, name


def test_compose_has_the_four_services_with_health_checks_and_volumes() -> None:
    spec = compose()
    assert set(spec["services"]) == {"api", "worker", "redis", "postgres"}
    for name, service in spec["services"].items():
        assert service["healthcheck"]["test"], name
    assert set(spec["volumes"]) == {"storage", "redis", "postgres"}
    assert "storage:/data/storage" in spec["services"]["api"]["volumes"]
    assert spec["services"]["api"]["volumes"] == spec["services"]["worker"]["volumes"]


def test_the_api_and_workers_share_the_same_settings() -> None:
    spec = compose()
    api, worker = spec["services"]["api"]["environment"], spec["services"]["worker"]["environment"]
    assert api == worker
    assert (
        api["FLAPSCOPE_DATABASE_URL"].startswith("postgresql+psycopg://")
        and "@postgres:5432/" in api["FLAPSCOPE_DATABASE_URL"]
    )
    assert api["FLAPSCOPE_BROKER_URL"] == "redis://redis:6379/0"
    assert {"FLAPSCOPE_STORAGE_URL", "FLAPSCOPE_ENVIRONMENT"} <= set(api)


def test_workers_can_be_scaled() -> None:
    worker = compose()["services"]["worker"]
    # --scale needs no fixed container name and no host port.
    assert "container_name" not in worker and "ports" not in worker
    assert worker["command"][:2] == ["flapscope", "worker"]
    assert worker["depends_on"]["api"]["condition"] == "service_healthy"


def test_the_image_installs_from_the_lock_file() -> None:
    lines = (ROOT / "Dockerfile").read_text().splitlines()
    assert "COPY requirements.lock ./" in lines
    assert any(line.strip() == "RUN pip install -r requirements.lock" for line in lines)
    assert any("--no-deps" in line for line in lines)


def test_every_mounted_path_is_created_for_the_app_user_before_it_runs() -> None:
    # Docker creates a missing mount point root-owned; the app runs as uid 1000 and must write there.
    text = (ROOT / "Dockerfile").read_text()
    before_user = text.split("\nUSER ", 1)[0]
    made = {
        path
        for line in before_user.replace("\\\n", " ").splitlines()
        if "mkdir -p" in line and "chown" in line
        for path in line.split("mkdir -p", 1)[1].split("&&", 1)[0].split()
    }
    owned = [line for line in before_user.splitlines() if "chown -R flapscope:flapscope /data" in line]
    assert owned, "the image gives /data (and all under it) to the app user"
    mounts = {
        volume.split(":", 1)[1]
        for name in ("api", "worker")
        for volume in compose()["services"][name]["volumes"]
    }
    assert mounts == {"/data/storage"}
    for mount in mounts:
        assert mount in made and mount.startswith("/data/")
