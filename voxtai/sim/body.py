"""Voxel bodies: materials, the paper's fixed morphologies, validation.

A body is an integer matrix, row 0 at the top, with materials 0 (empty), 1 (rigid), 2 (soft),
3 (horizontal actuator) and 4 (vertical actuator). Everything downstream assumes a body passed
:func:`validate_body`, so that is where bad input is caught and named.
"""

from __future__ import annotations

import functools
import warnings
from pathlib import Path

import numpy as np

from voxtai.errors import VoxtaiError
from voxtai.files import require_input_file

EMPTY, RIGID, SOFT, H_ACT, V_ACT = 0, 1, 2, 3, 4
N_MATERIALS = 5
FIXED = 5  # terrain only: its points never move
ACTUATORS = (H_ACT, V_ACT)
# Bigger boxes compile ever larger thread-local arrays into the kernel (paper and EvoGym: 5x5).
MAX_BODY_SIDE = 10
MAX_BODY_FILE_BYTES = 1 << 20
BODY_STRING_CHARS = set("0123456789/, ")

# Paper §7.1: all four are made of horizontal actuators only.
NAMED_BODIES: dict[str, list[list[int]]] = {
    "biped": [
        [0, 0, 0, 0, 0],
        [3, 3, 3, 3, 3],
        [3, 3, 3, 3, 3],
        [3, 3, 0, 3, 3],
        [3, 3, 0, 3, 3],
    ],
    "worm": [
        [0, 0, 0, 0, 0],
        [0, 0, 0, 0, 0],
        [0, 0, 0, 0, 0],
        [3, 3, 3, 3, 3],
        [3, 3, 3, 3, 3],
    ],
    "triped": [
        [3, 3, 3, 3, 3],
        [3, 3, 3, 3, 3],
        [3, 0, 3, 0, 3],
        [3, 0, 3, 0, 3],
        [3, 0, 3, 0, 3],
    ],
    "block": [[3] * 5 for _ in range(5)],
}


def named_body(name: str) -> np.ndarray:
    """One of the paper's fixed morphologies as an int64 matrix."""
    if name not in NAMED_BODIES:
        raise VoxtaiError(f"unknown body {name!r}; known: {', '.join(NAMED_BODIES)}")
    return np.array(NAMED_BODIES[name], dtype=np.int64)


@functools.cache
def _column_bits(rows: int, cols: int) -> tuple[int, int]:
    """Bit masks of a rows x cols grid's first and last column (cell r, c is bit r * cols + c)."""
    first = sum(1 << (r * cols) for r in range(rows))
    return first, first << (cols - 1)


def is_connected(body: np.ndarray) -> bool:
    """True when the non-empty cells form one 4-connected component (and there is at least one).

    The cells are bits of one integer and the component grows by shifts (a bit flood fill), a
    few times faster than a search over cells: the mutation operator asks this for every
    changed cell it tries."""
    filled = np.asarray(body) != EMPTY
    rows, cols = filled.shape
    cells = int.from_bytes(np.packbits(filled.ravel(), bitorder="little").tobytes(), "little")
    if cells == 0:
        return False
    first, last = _column_bits(rows, cols)
    reached = cells & -cells  # the first filled cell
    while True:
        grown = cells & (reached | ((reached << 1) & ~first) | ((reached >> 1) & ~last)
                         | (reached << cols) | (reached >> cols))
        if grown == reached:
            return reached == cells
        reached = grown


def validate_body(body, name: str = "body", shape: tuple[int, int] | None = None) -> np.ndarray:
    """Return `body` as an int64 matrix, or raise a VoxtaiError naming `name` and the problem."""
    try:
        arr = np.asarray(body)
    except ValueError:  # ragged nested lists
        raise VoxtaiError(f"{name}: a body must be a rectangular 2-D matrix") from None
    if arr.ndim != 2 or 0 in arr.shape:
        raise VoxtaiError(f"{name}: a body must be a non-empty 2-D matrix, got shape {arr.shape}")
    if max(arr.shape) > MAX_BODY_SIDE:
        raise VoxtaiError(f"{name}: a {arr.shape[0]}x{arr.shape[1]} body is larger than the "
                          f"{MAX_BODY_SIDE}x{MAX_BODY_SIDE} limit")
    if shape is not None and arr.shape != tuple(shape):
        raise VoxtaiError(f"{name}: expected a {shape[0]}x{shape[1]} body, got {arr.shape[0]}x{arr.shape[1]}")
    if arr.dtype.kind not in "iuf" or not np.all(np.isfinite(arr)) or np.any(arr != np.round(arr)):
        raise VoxtaiError(f"{name}: materials must be integers 0..4 (got {arr.dtype} values)"
                          if arr.dtype.kind not in "iuf" else f"{name}: materials must be integers 0..4")
    if arr.min() < 0 or arr.max() >= N_MATERIALS:  # before the cast, which would wrap values like 1e20
        bad = sorted(set(arr[(arr < 0) | (arr >= N_MATERIALS)].tolist()))
        raise VoxtaiError(f"{name}: material(s) {', '.join(f'{b:g}' for b in bad[:5])} outside 0..4")
    arr = arr.astype(np.int64)
    if not np.any(arr != EMPTY):
        raise VoxtaiError(f"{name}: the body has no voxels")
    if not is_connected(arr):
        raise VoxtaiError(f"{name}: the body is disconnected (voxels must form one 4-connected piece)")
    if not np.any(np.isin(arr, ACTUATORS)):
        raise VoxtaiError(f"{name}: the body has no actuator (material 3 or 4)")
    if np.count_nonzero(arr) == 1:
        # EvoGym hands a one-voxel robot an uninitialised connection array (physics spec §7).
        raise VoxtaiError(f"{name}: a one-voxel body is not supported")
    return arr


def body_to_string(body: np.ndarray) -> str:
    """Rows joined by '/', e.g. '00000/33333/...': compact and readable in CSV files."""
    return "/".join("".join(str(int(v)) for v in row) for row in body)


def body_from_string(text: str, name: str = "body") -> np.ndarray:
    rows = [r for r in text.strip().replace(",", "/").split("/") if r]
    if not rows or any(not (r.isascii() and r.isdigit()) for r in rows) or len({len(r) for r in rows}) != 1:
        shown = text if len(text) <= 80 else text[:77] + "..."
        raise VoxtaiError(f"{name}: not a body name ({', '.join(NAMED_BODIES)}), an existing body file, or a "
                          f"body string (rows of digits 0-4 separated by '/'): {shown!r}")
    if len(rows) > MAX_BODY_SIDE or len(rows[0]) > MAX_BODY_SIDE:
        raise VoxtaiError(f"{name}: a {len(rows)}x{len(rows[0])} body is larger than the "
                          f"{MAX_BODY_SIDE}x{MAX_BODY_SIDE} limit")
    return validate_body(np.array([[int(ch) for ch in r] for r in rows]), name)


def load_body(spec: str) -> np.ndarray:
    """A body from a name (biped|worm|triped|block), a body string, or a .npy/.npz/.txt file."""
    if spec in NAMED_BODIES:
        return named_body(spec)
    if set(spec) <= BODY_STRING_CHARS:
        return body_from_string(spec, spec if len(spec) <= 80 else "body string")
    path = Path(spec)
    if path.suffix in {".npy", ".npz", ".txt", ".csv", ".json"} or path.exists():
        require_input_file(path, "body file", MAX_BODY_FILE_BYTES, spec)
        try:
            if path.suffix == ".npy":
                arr = np.load(path)
            elif path.suffix == ".npz":
                with np.load(path) as data:
                    if "body" not in data:
                        raise VoxtaiError(f"{spec}: the .npz file has no 'body' array")
                    arr = data["body"]
            elif path.suffix == ".json":
                import json

                arr = np.array(json.loads(path.read_text()))
            else:
                text = path.read_text().strip()
                if not text:
                    raise VoxtaiError(f"{spec}: the body file is empty")
                if "/" in text or "\n" not in text and text.isdigit():
                    return body_from_string(text, spec)
                with warnings.catch_warnings():  # numpy's warnings become this one line, not a second message
                    warnings.simplefilter("error")
                    arr = np.loadtxt(path, dtype=float, delimiter="," if "," in text else None, ndmin=2)
        except VoxtaiError:
            raise
        except Exception as exc:  # malformed file of any kind: name it, no traceback
            raise VoxtaiError(f"{spec}: cannot read body file ({exc})") from None
        return validate_body(arr, spec)
    return body_from_string(spec, spec)
