"""Writing result files so that a crash never leaves a half-written one: write, fsync, rename."""

from __future__ import annotations

import io
import os
from pathlib import Path

import numpy as np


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
