"""Raw uploads and images, kept by key under one fsspec root (a folder by default).

Keys are ``/`` paths such as ``campaigns/<id>/sessions/<id>/files/left/r0000_a00.png``.
Every write returns the SHA-256 of what was written, which the database keeps so that a
file can be checked before it is used again.
"""

from __future__ import annotations

import hashlib
import mmap
import posixpath
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import IO, Any
from urllib.parse import urlsplit

import fsspec
from fsspec.implementations.local import LocalFileSystem

from flapscope.formats import check_relative_path


def sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


class StorageError(RuntimeError):
    """A stored file that is missing or whose checksum differs from the one recorded."""


class Storage:
    """Bytes by key under ``url`` (any fsspec URL; a plain path is a local folder).

    ``options`` go to the URL's fsspec filesystem (``FLAPSCOPE_STORAGE_OPTIONS``): for
    ``s3://bucket/prefix`` (s3fs) an ``endpoint_url`` for an S3-compatible server (MinIO), and
    ``key``/``secret`` unless the AWS variables give them. An object store's listings are never
    cached: other processes, on other machines, write and delete under the same prefix.
    """

    def __init__(self, url: str, options: Mapping[str, Any] | None = None) -> None:
        self.url = url
        opts = dict(options or {})
        if urlsplit(url).scheme not in ("", "file", "local"):
            opts.setdefault("use_listings_cache", False)
        self.fs, root = fsspec.core.url_to_fs(url, **opts)
        self.root = root.rstrip("/")
        if isinstance(self.fs, LocalFileSystem):
            self.fs.makedirs(self.root, exist_ok=True)

    def prepare(self) -> None:
        """Make the root if it is missing: a local folder, or an object store's bucket (what a
        fresh MinIO needs; an existing bucket is left as it is). OSError if it cannot be made."""
        if isinstance(self.fs, LocalFileSystem):
            self.fs.makedirs(self.root, exist_ok=True)
            return
        bucket = self.root.split("/", 1)[0]
        if not self.fs.exists(bucket):
            self.fs.makedirs(bucket, exist_ok=True)

    def _path(self, key: str) -> str:
        reason = check_relative_path(key)
        if reason is not None:
            raise ValueError(f"storage key {reason}")
        return posixpath.join(self.root, key)

    def put(self, key: str, data: bytes) -> str:
        """Write ``data`` at ``key`` (replacing it); return its SHA-256."""
        path = self._path(key)
        if isinstance(self.fs, LocalFileSystem):
            self.fs.makedirs(posixpath.dirname(path), exist_ok=True)
        self.fs.pipe_file(path, data)
        return sha256(data)

    def put_stream(self, key: str, source: IO[bytes], *, chunk: int = 1 << 20) -> str:
        """Write what ``source`` reads at ``key``, a chunk at a time (never whole in memory);
        return its SHA-256."""
        path = self._path(key)
        if isinstance(self.fs, LocalFileSystem):
            self.fs.makedirs(posixpath.dirname(path), exist_ok=True)
        h = hashlib.sha256()
        with self.fs.open(path, "wb") as out:
            while block := source.read(chunk):
                h.update(block)
                out.write(block)
        return h.hexdigest()

    def put_file(self, key: str, local: Path) -> str:
        """Copy the local file ``local`` to ``key``, streamed; return its SHA-256."""
        with local.open("rb") as fh:
            return self.put_stream(key, fh)

    def get(self, key: str, *, sha: str | None = None) -> bytes:
        """The bytes at ``key``; StorageError if missing or if they do not match ``sha``."""
        try:
            data = bytes(self.fs.cat_file(self._path(key)))
        except FileNotFoundError as exc:
            # The key, never the storage root: this message reaches clients (a frame's error).
            raise StorageError(f"stored file {key!r} is missing from storage; re-upload it") from exc
        if sha is not None and sha256(data) != sha:
            raise StorageError(f"stored file {key!r} does not match its recorded SHA-256; re-upload it")
        return data

    def get_buffer(self, key: str, *, sha: str | None = None) -> bytes | mmap.mmap:
        """As :meth:`get`, but a local file is mapped rather than copied (an uncompressed TIFF is
        then measured straight from the page cache); checked against ``sha`` all the same."""
        if not isinstance(self.fs, LocalFileSystem):
            return self.get(key, sha=sha)
        try:
            with open(self._path(key), "rb") as fh:
                data: bytes | mmap.mmap = mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ)
        except FileNotFoundError as exc:
            raise StorageError(f"stored file {key!r} is missing from storage; re-upload it") from exc
        except ValueError:  # an empty file cannot be mapped
            data = b""
        if sha is not None and hashlib.sha256(data).hexdigest() != sha:
            raise StorageError(f"stored file {key!r} does not match its recorded SHA-256; re-upload it")
        return data

    def sizes(self, prefix: str) -> dict[str, int]:
        """Every key under ``prefix`` with its size in bytes, from one listing."""
        base = self._path(prefix.rstrip("/"))
        if not self.fs.exists(base):
            return {}
        found = self.fs.find(base, detail=True)
        return {posixpath.relpath(p, self.root): int(info["size"]) for p, info in sorted(found.items())}

    def open_write(self, key: str) -> IO[bytes]:
        """A file to write at ``key`` a piece at a time (an object store's is sent in blocks)."""
        path = self._path(key)
        if isinstance(self.fs, LocalFileSystem):
            self.fs.makedirs(posixpath.dirname(path), exist_ok=True)
        return self.fs.open(path, "wb")  # type: ignore[no-any-return]

    def move(self, src: str, dst: str) -> None:
        """Move one file to another key (a rename in a folder, a copy then delete in a bucket)."""
        target = self._path(dst)
        if isinstance(self.fs, LocalFileSystem):
            self.fs.makedirs(posixpath.dirname(target), exist_ok=True)
        self.fs.mv(self._path(src), target)

    def copy_to(self, key: str, out: IO[bytes], digest: Any, *, chunk: int = 1 << 20) -> None:
        """Append the file at ``key`` to ``out`` a chunk at a time, feeding ``digest`` (a hashlib hash)."""
        with self.fs.open(self._path(key), "rb") as fh:
            while block := fh.read(chunk):
                digest.update(block)
                out.write(block)

    def exists(self, key: str) -> bool:
        return bool(self.fs.exists(self._path(key)))

    def delete(self, key: str) -> None:
        """Remove one file; nothing if it is not there."""
        path = self._path(key)
        if self.fs.exists(path):
            self.fs.rm_file(path)

    def delete_prefix(self, prefix: str) -> None:
        """Remove every file under ``prefix`` (a key folder); nothing if there is none."""
        path = self._path(prefix.rstrip("/"))
        if self.fs.exists(path):
            self.fs.rm(path, recursive=True)

    def keys(self, prefix: str = "") -> Iterator[str]:
        """Every key under ``prefix``, sorted."""
        base = self._path(prefix.rstrip("/")) if prefix else self.root
        if not self.fs.exists(base):
            return
        for p in sorted(self.fs.find(base)):
            yield posixpath.relpath(p, self.root)


class StoredBundle:
    """A :class:`flapscope.formats.Bundle` over stored files: bundle path -> (key, sha256)."""

    def __init__(self, storage: Storage, files: dict[str, tuple[str, str]], name: str = "") -> None:
        self.storage = storage
        self._files = files
        self.name = name

    def exists(self, path: str) -> bool:
        return path in self._files

    def read_bytes(self, path: str) -> bytes:
        if path not in self._files:
            raise FileNotFoundError(f"{posixpath.join(self.name, path)}: not stored")
        key, sha = self._files[path]
        return self.storage.get(key, sha=sha)

    def read_head(self, path: str, n: int) -> bytes:
        """The first ``n`` bytes of a stored file (read whole: stored files are checked by hash)."""
        return self.read_bytes(path)[:n]

    def files(self) -> Iterator[str]:
        yield from sorted(self._files)

    def sub(self, prefix: str) -> StoredBundle:
        p = prefix.rstrip("/") + "/"
        inner = {k[len(p) :]: v for k, v in self._files.items() if k.startswith(p)}
        return StoredBundle(self.storage, inner, posixpath.join(self.name, prefix))
