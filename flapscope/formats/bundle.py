"""A folder or a zip archive holding a spec file and the files it names.

Paths inside a bundle always use ``/``, are relative to the bundle's root and never
leave it; :func:`check_relative_path` says why a path is refused.
"""

from __future__ import annotations

import io
import mmap
import posixpath
import zipfile
from collections.abc import Iterator
from pathlib import Path, PurePosixPath
from typing import Protocol


def check_relative_path(path: str) -> str | None:
    """Return why ``path`` may not name a file inside a bundle, or None if it may."""
    if not path:
        return "is empty"
    if "\\" in path:
        return f"{path!r} uses '\\'; paths use '/'"
    if path.startswith("/") or PurePosixPath(path).is_absolute() or (len(path) > 1 and path[1] == ":"):
        return f"{path!r} is an absolute path; paths are relative to the file's folder"
    parts = PurePosixPath(path).parts
    if ".." in parts:
        return f"{path!r} leaves its folder ('..')"
    if "\x00" in path:
        return f"{path!r} contains a NUL character"
    return None


def _normal(path: str) -> str:
    """``path`` without ``.`` parts or doubled slashes (as a zip names its members)."""
    return PurePosixPath(path).as_posix()


class Bundle(Protocol):
    """Read access to the files of a folder or an archive, by relative ``/`` path."""

    name: str

    def exists(self, path: str) -> bool: ...

    def read_bytes(self, path: str) -> bytes: ...

    def read_head(self, path: str, n: int) -> bytes: ...

    def files(self) -> Iterator[str]: ...

    def sub(self, prefix: str) -> Bundle: ...


class FolderBundle:
    """The files under one folder on disk."""

    def __init__(self, root: Path | str, name: str | None = None) -> None:
        self.root = Path(root)
        self.name = name if name is not None else str(self.root)

    def _path(self, path: str) -> Path:
        reason = check_relative_path(path)
        if reason is not None:
            raise ValueError(f"{self.name}: {reason}")
        return self.root / path

    def exists(self, path: str) -> bool:
        if check_relative_path(path) is not None:
            return False
        p = self.root / path
        # A symlink (of the file or of a folder on its way) could lead outside the folder:
        # only regular files that resolve inside it count.
        if not p.is_file() or p.is_symlink():
            return False
        return p.resolve().is_relative_to(self.root.resolve())

    def read_bytes(self, path: str) -> bytes:
        if not self.exists(path):
            raise FileNotFoundError(f"{self.name}: {path!r} is not a file inside the folder")
        return self._path(path).read_bytes()

    def read_mapped(self, path: str) -> mmap.mmap | bytes:
        """The file's bytes mapped into memory, read-only (``b""`` for an empty file): no copy
        is made, the pages are read as they are touched. For image files written once (a
        file shrunk while it is mapped would fault its reader)."""
        if not self.exists(path):
            raise FileNotFoundError(f"{self.name}: {path!r} is not a file inside the folder")
        with self._path(path).open("rb") as fh:
            try:
                mapped = mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ)
            except ValueError:  # an empty file cannot be mapped
                return b""
        if hasattr(mmap, "MADV_WILLNEED"):
            # Start reading it now, in the background: it is about to be decoded.
            mapped.madvise(mmap.MADV_WILLNEED)
        return mapped

    def read_head(self, path: str, n: int) -> bytes:
        """The first ``n`` bytes of a file, without reading the rest."""
        if not self.exists(path):
            raise FileNotFoundError(f"{self.name}: {path!r} is not a file inside the folder")
        with self._path(path).open("rb") as fh:
            return fh.read(n)

    def files(self) -> Iterator[str]:
        for p in sorted(self.root.rglob("*")):
            if p.is_file():
                yield p.relative_to(self.root).as_posix()

    def sub(self, prefix: str) -> FolderBundle:
        return FolderBundle(self._path(prefix), name=posixpath.join(self.name, prefix))


class ZipBundle:
    """The files of a zip archive, optionally under a prefix inside it."""

    def __init__(self, archive: zipfile.ZipFile, name: str, prefix: str = "") -> None:
        self.archive = archive
        self.name = name
        self.prefix = prefix
        self._names = {n for n in archive.namelist() if not n.endswith("/")}

    @classmethod
    def open(cls, source: Path | str | bytes, name: str | None = None) -> ZipBundle:
        if isinstance(source, bytes):
            return cls(zipfile.ZipFile(io.BytesIO(source)), name or "upload.zip")
        return cls(zipfile.ZipFile(source), name or str(source))

    def exists(self, path: str) -> bool:
        if check_relative_path(path) is not None:
            return False
        return self.prefix + _normal(path) in self._names

    def read_bytes(self, path: str) -> bytes:
        reason = check_relative_path(path)
        if reason is not None:
            raise ValueError(f"{self.name}: {reason}")
        return self.archive.read(self.prefix + _normal(path))

    def read_head(self, path: str, n: int) -> bytes:
        """The first ``n`` bytes of a member, without inflating the rest."""
        reason = check_relative_path(path)
        if reason is not None:
            raise ValueError(f"{self.name}: {reason}")
        with self.archive.open(self.prefix + _normal(path)) as fh:
            return fh.read(n)

    def files(self) -> Iterator[str]:
        for n in sorted(self._names):
            if n.startswith(self.prefix):
                yield n[len(self.prefix) :]

    def sub(self, prefix: str) -> ZipBundle:
        reason = check_relative_path(prefix)
        if reason is not None:
            raise ValueError(f"{self.name}: {reason}")
        return ZipBundle(
            self.archive, posixpath.join(self.name, prefix), self.prefix + prefix.rstrip("/") + "/"
        )


def open_bundle(source: Path | str) -> FolderBundle | ZipBundle:
    """Open a folder or a zip archive; a zip whose files all lie in one top folder is entered."""
    path = Path(source)
    if path.is_dir():
        return FolderBundle(path)
    if zipfile.is_zipfile(path):
        return enter_single_root(ZipBundle.open(path))
    raise FileNotFoundError(f"{path}: is neither a folder nor a zip archive")


def enter_single_root(bundle: ZipBundle) -> ZipBundle:
    """Return the bundle inside the archive's single top-level folder, if it has exactly one."""
    # Archivers' own folders (macOS's __MACOSX/) and hidden files do not count.
    names = [
        n for n in bundle.files() if not n.startswith("__MACOSX/") and not n.split("/")[-1].startswith(".")
    ]
    tops = {n.split("/", 1)[0] for n in names}
    if len(tops) == 1:
        top = next(iter(tops))
        if any("/" in n for n in names) and all(n.startswith(top + "/") for n in names):
            return bundle.sub(top)
    return bundle
