"""Inputs that once took the API's memory with them (issue 11, item 4), made small on the wire:
honest images far larger than any rig's, compressed to almost nothing; and reading a process's
resident memory from /proc."""

from __future__ import annotations

import struct
import zlib
from pathlib import Path


def _chunk(kind: bytes, data: bytes) -> bytes:
    return (
        struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)
    )


def blank_png(width: int, height: int, *, bit_depth: int = 16) -> bytes:
    """A valid grayscale PNG of ``width`` x ``height`` zero pixels: a decoder must allocate all of
    them (``width * height * bit_depth / 8`` bytes), though the file is a few hundred kB."""
    row = b"\0" * (1 + width * bit_depth // 8)  # filter byte 0, then the zero samples
    z = zlib.compressobj(9)
    parts = [z.compress(row) for _ in range(height)]
    parts.append(z.flush())
    ihdr = struct.pack(">IIBBBBB", width, height, bit_depth, 0, 0, 0, 0)
    return (
        b"\x89PNG\r\n\x1a\n" + _chunk(b"IHDR", ihdr) + _chunk(b"IDAT", b"".join(parts)) + _chunk(b"IEND", b"")
    )


def rss_bytes(pid: int) -> int:
    """The resident memory of process ``pid`` now (VmRSS)."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) * 1024
    raise RuntimeError(f"no VmRSS for process {pid}")


def peak_rss_bytes(pid: int) -> int:
    """The peak resident memory of process ``pid`` so far (VmHWM)."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) * 1024
    raise RuntimeError(f"no VmHWM for process {pid}")
