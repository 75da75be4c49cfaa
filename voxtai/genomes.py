"""Genome files: a flat float64 vector (.npy) or an .npz holding `genome` (and optionally more)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from voxtai.controllers import Architecture
from voxtai.errors import VoxtaiError


def load_genome(path: Path, arch: Architecture) -> torch.Tensor:
    path = Path(path)
    if not path.exists():
        raise VoxtaiError(f"{path}: no such genome file")
    try:
        if path.suffix == ".npz":
            with np.load(path) as data:
                if "genome" not in data:
                    raise VoxtaiError(f"{path}: the .npz file has no 'genome' array")
                vector = data["genome"]
        else:
            vector = np.load(path)
    except VoxtaiError:
        raise
    except Exception as exc:
        raise VoxtaiError(f"{path}: cannot read genome file ({exc})") from None
    vector = np.asarray(vector, dtype=np.float64)
    if vector.ndim != 1:
        raise VoxtaiError(f"{path}: a genome is a flat vector, got shape {vector.shape}")
    return arch.check(torch.from_numpy(vector), str(path))[0]
