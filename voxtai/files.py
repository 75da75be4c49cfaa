"""Writing result files so that a crash never leaves a half-written one: write, fsync, rename."""

from __future__ import annotations

import gzip
import io
import lzma
import os
from pathlib import Path

import numpy as np

from voxtai.errors import VoxtaiError


def atomic_write(path: Path, data: bytes) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    try:
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:  # a full disk or an interrupt leaves the old file and no stale temporary
        tmp.unlink(missing_ok=True)
        raise


def npz_bytes(**arrays) -> bytes:
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return buf.getvalue()


def require_input_file(path: Path, what: str, max_bytes: int, name: str | None = None) -> Path:
    """`path` as an existing regular file of at most `max_bytes`, or a one-line error naming it
    (`name`, default the path) and `what` it should be (e.g. "body file")."""
    path, name = Path(path), name or str(path)
    if not path.exists():
        raise VoxtaiError(f"{name}: no such {what}")
    if not path.is_file():
        raise VoxtaiError(f"{name}: not a file (expected a {what})")
    size = path.stat().st_size
    if size > max_bytes:
        raise VoxtaiError(f"{name}: {size:,} bytes is too large for a {what}")
    return path


def check_output_dir(path: Path, flag: str = "--out") -> Path:
    """`path` as a place for a directory of results: one, or nothing yet (no file in the way),
    or a one-line error; nothing is made here, so a refusal later leaves nothing behind."""
    path = Path(path)
    for p in (path, *path.parents):
        if p.exists():
            if not p.is_dir():
                raise VoxtaiError(f"{path}: {'exists' if p == path else f'{p} exists'} and is not a directory; "
                                  f"choose another {flag}")
            break
    return path


# A published log is packed with xz (a 1000-generation genealogy: about 6 MB, against 11 MB as gzip);
# gzip-packed logs, the form published before, are still read.
PACKED_SUFFIXES = {".xz": lzma, ".gz": gzip}


def pack_log(data: bytes) -> bytes:
    return lzma.compress(data, preset=9)


def packed_log(plain: Path) -> Path:
    """The packed form of log `plain` that exists (xz first), else its xz name."""
    found = [plain.with_name(plain.name + s) for s in PACKED_SUFFIXES if plain.with_name(plain.name + s).exists()]
    return found[0] if found else plain.with_name(plain.name + ".xz")


def unpack_log(path: Path) -> bytes:
    """A packed log's bytes; one line naming the file if it is not a readable one."""
    try:
        return PACKED_SUFFIXES[path.suffix].decompress(path.read_bytes())
    except (OSError, EOFError, gzip.BadGzipFile, lzma.LZMAError) as exc:
        raise VoxtaiError(f"{path}: not a readable {path.suffix[1:]} log ({exc})") from None
