"""A real S3-compatible server for the tests: moto's standalone server (`moto_server`, from the
dev dependencies) as a subprocess on a free port of the loopback, stopped after; and the
platform settings that put a stack's storage in one of its buckets."""

from __future__ import annotations

import contextlib
import json
import secrets
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import httpx

KEY = "testing"
SECRET = "testing"
REGION = "eu-west-1"  # us-east-1 takes no location constraint, which s3fs sends


@dataclass(frozen=True)
class S3Server:
    endpoint_url: str
    log: Path

    def options(self) -> dict[str, Any]:
        """fsspec (s3fs) options for this server: FLAPSCOPE_STORAGE_OPTIONS."""
        return {
            "endpoint_url": self.endpoint_url,
            "key": KEY,
            "secret": SECRET,
            "client_kwargs": {"region_name": REGION},
        }

    def filesystem(self) -> Any:
        import s3fs

        return s3fs.S3FileSystem(use_listings_cache=False, skip_instance_cache=True, **self.options())

    def new_bucket(self) -> str:
        name = f"flapscope-test-{secrets.token_hex(4)}"
        self.filesystem().mkdir(name)
        return name

    def settings(self, bucket: str, prefix: str = "flapscope") -> dict[str, str]:
        """The stack's settings (platform_env's keyword arguments) for storage in ``bucket``."""
        return {"storage_url": f"s3://{bucket}/{prefix}", "storage_options": json.dumps(self.options())}


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@contextlib.contextmanager
def moto_server(folder: Path) -> Iterator[S3Server]:
    """moto's S3 server on 127.0.0.1, its log under ``folder``; stopped (and waited for) after."""
    folder.mkdir(parents=True, exist_ok=True)
    port = _free_port()
    log = folder / "moto_server.log"
    exe = Path(sys.executable).with_name("moto_server")
    with log.open("wb") as fh:
        proc = subprocess.Popen(
            [str(exe), "-H", "127.0.0.1", "-p", str(port)], stdout=fh, stderr=subprocess.STDOUT
        )
    url = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + 60
        while True:
            if proc.poll() is not None:
                raise RuntimeError(f"moto_server exited ({proc.returncode}): {log.read_text()[-2000:]}")
            with contextlib.suppress(httpx.TransportError):
                if httpx.get(f"{url}/moto-api/", timeout=2).status_code < 500:
                    break
            if time.monotonic() > deadline:
                raise RuntimeError(f"moto_server did not answer within a minute: {log.read_text()[-2000:]}")
            time.sleep(0.1)
        yield S3Server(url, log)
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
