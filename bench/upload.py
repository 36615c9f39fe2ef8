"""A 10 GB upload against a real `flapscope serve`: the API's peak resident memory (read from
/proc) against its baseline at rest, raw and multipart, in this run.

The body is a valid campaign zip (campaign.json, a solved calibration, a small reference
session) padded with stored entries of incompressible bytes (480 MiB each) up to the size, made
on the fly as it is sent: the client holds a megabyte of it at a time, and nothing but the
API's spool and storage is written to disk (each campaign is deleted after its run).
FLAPSCOPE_BENCH_UPLOAD_GB changes the size (default 10). Issue 14's target: a peak under
300 MB. The machine is shared: the throughput printed varies with the others' load.
"""

from __future__ import annotations

import io
import os
import sys
import tempfile
import time
import zipfile
from collections.abc import Iterator
from pathlib import Path

import httpx

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from support.formats import labelled, write_campaign_folder
from support.probes import peak_rss_bytes, rss_bytes
from support.stack import Stack, platform_env

MB = 1e6
ENTRY = 480 * 2**20


class _Pipe(io.RawIOBase):
    """An unseekable sink for zipfile: what it writes is taken out a piece at a time."""

    def __init__(self) -> None:
        self.chunks: list[bytes] = []
        self.written = 0

    def writable(self) -> bool:
        return True

    def write(self, b: bytes) -> int:  # type: ignore[override]
        self.chunks.append(bytes(b))
        self.written += len(b)
        return len(b)

    def take(self) -> bytes:
        out = b"".join(self.chunks)
        self.chunks = []
        return out


def campaign_body(root: Path, size: int) -> Iterator[bytes]:
    """The campaign folder ``root`` zipped, padded to about ``size`` bytes, as it is made."""
    pipe = _Pipe()
    block = os.urandom(1 << 20)
    with zipfile.ZipFile(pipe, "w", zipfile.ZIP_STORED) as zf:  # type: ignore[arg-type]
        for p in sorted(root.rglob("*")):
            if p.is_file():
                zf.writestr(p.relative_to(root).as_posix(), p.read_bytes())
        yield pipe.take()
        n = 0
        while pipe.written < size:
            with zf.open(f"recordings/raw_{n:03d}.bin", "w", force_zip64=True) as fh:
                for _ in range(ENTRY // len(block)):
                    if pipe.written >= size:
                        break
                    fh.write(block)
                    yield pipe.take()
            n += 1
    yield pipe.take()


def _upload(stack: Stack, root: Path, size: int, how: str) -> tuple[int, float, float, int]:
    pid = stack.procs["api"].pid
    Path(f"/proc/{pid}/clear_refs").write_text("5")
    sent = {"n": 0}

    def body() -> Iterator[bytes]:
        for chunk in campaign_body(root, size):
            sent["n"] += len(chunk)
            yield chunk

    t0 = time.perf_counter()
    with httpx.Client(base_url=stack.base_url, timeout=3600.0) as c:
        if how == "raw":
            r = c.post(
                "/api/v1/campaigns", content=body(), headers={"Content-Type": "application/zip", **stack.auth}
            )
        else:
            boundary = "flapscope-bench-boundary"
            head = (
                f'--{boundary}\r\nContent-Disposition: form-data; name="file"; filename="c.zip"\r\n'
                "Content-Type: application/zip\r\n\r\n"
            ).encode()

            def multipart() -> Iterator[bytes]:
                yield head
                yield from body()
                yield f"\r\n--{boundary}--\r\n".encode()

            r = c.post(
                "/api/v1/campaigns",
                content=multipart(),
                headers={"Content-Type": f"multipart/form-data; boundary={boundary}", **stack.auth},
            )
        wall = time.perf_counter() - t0
        if r.status_code != 201:
            raise RuntimeError(f"the upload was refused: {r.status_code} {r.text[:300]}")
        c.delete(f"/api/v1/campaigns/{r.json()['id']}", headers=stack.auth)
    return r.status_code, wall, peak_rss_bytes(pid), sent["n"]


def main() -> None:
    gb = float(os.environ.get("FLAPSCOPE_BENCH_UPLOAD_GB", "10"))
    size = int(gb * 1e9)
    with tempfile.TemporaryDirectory(prefix="flapscope-bench-upload-") as tmp:
        home = Path(tmp)
        env = platform_env(
            home, max_upload_bytes=str(int(size * 1.1) + 2**20), max_uncompressed_bytes=str(4 * size)
        )
        stack = Stack(home, env)
        stack.start(worker=False)
        try:
            root = write_campaign_folder(home / "campaign", sessions={"ref": labelled("ref", "reference")})
            pid = stack.procs["api"].pid
            baseline = rss_bytes(pid)
            print(f"API at rest: {baseline / MB:.0f} MB resident (the baseline)")
            for how in ("raw", "multipart"):
                status, wall, peak, sent = _upload(stack, root, size, how)
                print(
                    f"{sent / 1e9:.2f} GB upload, {how}: {status} in {wall:.0f} s ({sent / MB / wall:.0f} MB/s); "
                    f"API peak {peak / MB:.0f} MB resident, {(peak - baseline) / MB:+.0f} MB over the baseline "
                    f"(target: peak under 300 MB)"
                )
        finally:
            stack.stop()


if __name__ == "__main__":
    main()
