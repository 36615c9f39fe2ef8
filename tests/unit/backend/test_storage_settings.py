"""FLAPSCOPE_STORAGE_OPTIONS is JSON for the storage URL's fsspec filesystem; a storage that lives
in one process is refused at start, saying which variable to change."""

from __future__ import annotations

import mmap
from pathlib import Path

import pytest

from backend.settings import Settings
from backend.storage import Storage, StorageError


def test_storage_options_are_read_as_json(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.setenv("FLAPSCOPE_STORAGE_URL", "s3://bucket/prefix")
    monkeypatch.setenv(
        "FLAPSCOPE_STORAGE_OPTIONS", '{"endpoint_url": "http://127.0.0.1:9", "key": "k", "secret": "s"}'
    )
    settings = Settings(home=tmp_path, _env_file=None)  # type: ignore[call-arg]
    assert settings.storage_options == {"endpoint_url": "http://127.0.0.1:9", "key": "k", "secret": "s"}
    storage = Storage(settings.resolved_storage_url, settings.storage_options)  # nothing sent yet
    assert storage.root == "bucket/prefix"
    assert storage.fs.endpoint_url == "http://127.0.0.1:9"
    assert storage.fs.dircache.use_listings_cache is False  # other machines write under the same prefix


def test_a_local_folder_is_made_and_its_files_are_mapped_and_checked(tmp_path: Path) -> None:
    storage = Storage(str(tmp_path / "a" / "b"))
    assert (tmp_path / "a" / "b").is_dir()
    storage.prepare()
    sha = storage.put("x/y.bin", b"pixels")
    mapped = storage.get_buffer("x/y.bin", sha=sha)
    assert isinstance(mapped, mmap.mmap) and bytes(mapped) == b"pixels"
    storage.put("x/empty.bin", b"")
    assert storage.get_buffer("x/empty.bin") == b""
    with pytest.raises(StorageError, match="does not match its recorded SHA-256"):
        storage.get_buffer("x/y.bin", sha="0" * 64)
    with pytest.raises(StorageError, match=r"'x/z\.bin' is missing"):
        storage.get_buffer("x/z.bin")


def test_memory_storage_is_refused(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="FLAPSCOPE_STORAGE_URL: memory:// storage lives in one process"):
        Settings(home=tmp_path, storage_url="memory://x", _env_file=None)  # type: ignore[call-arg]
