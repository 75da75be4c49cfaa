"""Genome files: a flat float64 vector (.npy) or an .npz holding `genome` (and optionally more)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from voxtai.control.controllers import Architecture
from voxtai.errors import VoxtaiError
from voxtai.files import require_input_file

MAX_GENOME_FILE_BYTES = 64 << 20  # a paper genome is about 55 kB


def load_genome(path: Path, arch: Architecture) -> torch.Tensor:
    path = require_input_file(path, "genome file", MAX_GENOME_FILE_BYTES)
    try:
        if path.suffix == ".npz":
            with np.load(path, allow_pickle=False) as data:
                if "genome" not in data:
                    raise VoxtaiError(f"{path}: the .npz file has no 'genome' array")
                vector = data["genome"]
        else:
            vector = np.load(path, allow_pickle=False)
    except VoxtaiError:
        raise
    except Exception as exc:
        raise VoxtaiError(f"{path}: cannot read genome file (not a numpy .npy/.npz array file: "
                          f"{type(exc).__name__})") from None
    if vector.dtype.kind not in "iuf":
        raise VoxtaiError(f"{path}: a genome holds real numbers, got {vector.dtype} values")
    vector = np.asarray(vector, dtype=np.float64)
    if vector.ndim != 1:
        raise VoxtaiError(f"{path}: a genome is a flat vector, got shape {vector.shape}")
    return arch.check(torch.from_numpy(vector), str(path))[0]
