"""Checkpoints as data only: one .npz of plain arrays plus a JSON header, validated on load.

A checkpoint never holds code (no pickle), so a forged file can at worst be refused. Layout:
  meta         uint8 bytes of a JSON object: format, version, generation, the run's configuration,
               per repetition its index, seed and numpy RNG state (PCG64 integers), and per log file
               its size and a digest of its last bytes at the time of the checkpoint
  torch_rng    (R, S) uint8, each repetition's torch generator state
  next_id      (R,) int64
  id, parent, born, age   (R, P) int64 of the population, in its order
  kind         (R, P) int8, index into MEMBER_KINDS
  fitness, parent_fitness (R, P) float64
  body_fitness (R, P, K) float64, NaN padded; body_fitness_len (R, P) int64
  genome       (R, P, N) float64
  body         (R, P, H, W) int64, co-optimisation runs only
"""

from __future__ import annotations

import hashlib
import json
import zipfile
from dataclasses import asdict
from pathlib import Path

import numpy as np
import torch

from voxtai.sim.body import N_MATERIALS, validate_body
from voxtai.evolve.config import RunConfig, from_dict
from voxtai.errors import VoxtaiError
from voxtai.evolve.episodes import task_architecture
from voxtai.evolve.evolution import BODY, CONTROLLER, RANDOM, Member, Repetition
from voxtai.files import atomic_write, npz_bytes

FORMAT = "voxtai-checkpoint"
VERSION = 1
NAME = "checkpoint.npz"
LEGACY_NAME = "checkpoint.pkl"
MEMBER_KINDS = (RANDOM, BODY, CONTROLLER)
TAIL_BYTES = 65536  # how much of a log's end the digest covers: enough to tell logs apart, cheap


def log_mark(path: Path, size: int | None = None) -> dict:
    """Size of a log and a digest of its last TAIL_BYTES up to that size."""
    size = path.stat().st_size if size is None else size
    with open(path, "rb") as f:
        f.seek(max(0, size - TAIL_BYTES))
        tail = f.read(size - max(0, size - TAIL_BYTES))
    return {"size": size, "tail_sha256": hashlib.sha256(tail).hexdigest()}


def save(path: Path, generation: int, config: RunConfig, reps: list[Repetition], logs: dict[str, dict]) -> None:
    meta = {"format": FORMAT, "version": VERSION, "generation": generation, "config": asdict(config),
            "reps": [{"index": r.index, "seed": r.seed, "rng": r.rng.bit_generator.state} for r in reps],
            "logs": logs}
    members = [r.members for r in reps]

    def table(get, dtype):
        return np.array([[get(m) for m in row] for row in members], dtype=dtype)

    width = max((len(m.body_fitness) for row in members for m in row), default=0)
    body_fitness = np.full((len(reps), len(members[0]), width), np.nan)
    for i, row in enumerate(members):
        for j, m in enumerate(row):
            body_fitness[i, j, :len(m.body_fitness)] = m.body_fitness
    arrays = dict(
        meta=np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8),
        torch_rng=np.stack([r.torch_rng.get_state().numpy() for r in reps]),
        next_id=np.array([r.next_id for r in reps], dtype=np.int64),
        id=table(lambda m: m.id, np.int64), parent=table(lambda m: m.parent, np.int64),
        born=table(lambda m: m.born, np.int64), age=table(lambda m: m.age, np.int64),
        kind=table(lambda m: MEMBER_KINDS.index(m.kind), np.int8),
        fitness=table(lambda m: m.fitness, np.float64), parent_fitness=table(lambda m: m.parent_fitness, np.float64),
        body_fitness=body_fitness, body_fitness_len=table(lambda m: len(m.body_fitness), np.int64),
        genome=np.stack([torch.stack([m.genome for m in row]).numpy() for row in members]),
    )
    if members[0][0].body is not None:
        arrays["body"] = np.stack([np.stack([m.body for m in row]) for row in members]).astype(np.int64)
    atomic_write(path, npz_bytes(**arrays))


class _Reader:
    """Typed access to a checkpoint's arrays; every problem becomes one line naming the file."""

    def __init__(self, path: Path):
        self.path = path
        try:
            with np.load(path, allow_pickle=False) as data:
                self.arrays = {k: data[k] for k in data.files}
            self.meta = json.loads(self.arrays.pop("meta").tobytes().decode())
        except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile, UnicodeDecodeError) as exc:
            raise self.error(f"not a readable voxtai checkpoint ({type(exc).__name__}: {exc})") from None
        if not isinstance(self.meta, dict) or self.meta.get("format") != FORMAT:
            raise self.error("not a voxtai checkpoint (no format header)")
        if self.meta.get("version") != VERSION:
            raise self.error(f"checkpoint format version {self.meta.get('version')!r}; this voxtai reads {VERSION}")

    def error(self, why: str) -> VoxtaiError:
        return VoxtaiError(f"{self.path}: {why}")

    def array(self, key: str, shape: tuple, kind: str) -> np.ndarray:
        """The array `key` with the given shape (None = any size) and dtype kind ('i', 'f', 'u')."""
        if key not in self.arrays:
            raise self.error(f"array {key!r} is missing")
        a = self.arrays[key]
        ok_kind = a.dtype.kind == kind or (kind == "i" and a.dtype.kind == "u")
        if not ok_kind or a.ndim != len(shape) or any(s is not None and s != n for s, n in zip(shape, a.shape)):
            raise self.error(f"array {key!r} has dtype {a.dtype} and shape {a.shape}; expected "
                             f"{'integer' if kind in 'iu' else 'float'} {tuple('?' if s is None else s for s in shape)}")
        return a

    def field(self, obj: dict, key: str, kind: type):
        value = obj.get(key) if isinstance(obj, dict) else None
        if not isinstance(value, kind) or (kind is int and isinstance(value, bool)):
            raise self.error(f"header field {key!r} is missing or not {kind.__name__}")
        return value


def load(path: Path, config: RunConfig) -> tuple[int, list[Repetition], dict[str, dict]]:
    """(generation, repetitions, log marks) of a checkpoint written for `config`, or a one-line error."""
    r = _Reader(Path(path))
    meta = r.meta
    try:
        stored = from_dict(r.field(meta, "config", dict), f"{path} (its configuration)")
    except VoxtaiError as exc:
        raise r.error(f"its configuration does not load ({exc})") from None
    if not stored.starts(config):  # a run carried to more generations continues its last checkpoint
        raise r.error("written under another configuration than this run's config.toml")
    generation = r.field(meta, "generation", int)
    if not 0 <= generation <= stored.total_generations:
        raise r.error(f"generation {generation} outside 0..{stored.total_generations}")
    reps_meta = r.field(meta, "reps", list)
    n_reps, pop = config.reps, config.population
    if len(reps_meta) != n_reps:
        raise r.error(f"holds {len(reps_meta)} repetitions, the run has {n_reps}")
    logs = r.field(meta, "logs", dict)
    for mark in logs.values():
        r.field(mark, "size", int)
        r.field(mark, "tail_sha256", str)

    arch = task_architecture(config.controller, config.task)  # the task's world inputs lengthen the genome
    genome = r.array("genome", (n_reps, pop, arch.n_params), "f")
    ints = {k: r.array(k, (n_reps, pop), "i") for k in ("id", "parent", "born", "age")}
    kind = r.array("kind", (n_reps, pop), "i")
    fitness = r.array("fitness", (n_reps, pop), "f")
    parent_fitness = r.array("parent_fitness", (n_reps, pop), "f")
    body_fitness = r.array("body_fitness", (n_reps, pop, None), "f")
    body_fitness_len = r.array("body_fitness_len", (n_reps, pop), "i")
    next_id = r.array("next_id", (n_reps,), "i")
    torch_rng = r.array("torch_rng", (n_reps, None), "u")
    if kind.min() < 0 or kind.max() >= len(MEMBER_KINDS):
        raise r.error("member kinds outside the known ones")
    if body_fitness_len.min() < 0 or body_fitness_len.max() > body_fitness.shape[2]:
        raise r.error("body_fitness_len does not fit body_fitness")
    if config.experiment == "coopt":
        bodies = r.array("body", (n_reps, pop, None, None), "i")
        if bodies.min() < 0 or bodies.max() >= N_MATERIALS:
            raise r.error("body materials outside 0..4")
    else:
        bodies = None

    reps = []
    for i, rm in enumerate(reps_meta):
        index, seed = r.field(rm, "index", int), r.field(rm, "seed", int)
        if index != config.first_rep + i or seed != config.seed + index:
            raise r.error(f"repetition {i} is index {index} with seed {seed}; the run expects "
                          f"{config.first_rep + i} with seed {config.seed + config.first_rep + i}")
        rep = Repetition.start(index, seed)
        try:
            rep.rng.bit_generator.state = r.field(rm, "rng", dict)
            rep.torch_rng.set_state(torch.from_numpy(torch_rng[i].astype(np.uint8)))
        except (TypeError, ValueError, KeyError, RuntimeError) as exc:
            raise r.error(f"repetition {index}: unusable RNG state ({exc})") from None
        rep.next_id = int(next_id[i])
        if bodies is not None:
            for j in range(pop):
                validate_body(bodies[i, j], f"{path}: repetition {index}, member {j}")
        rep.members = [Member(id=int(ints["id"][i, j]), parent=int(ints["parent"][i, j]),
                              kind=MEMBER_KINDS[int(kind[i, j])],
                              body=None if bodies is None else bodies[i, j].astype(np.int64),
                              genome=torch.from_numpy(genome[i, j].astype(np.float64)), born=int(ints["born"][i, j]),
                              parent_fitness=float(parent_fitness[i, j]), fitness=float(fitness[i, j]),
                              body_fitness=tuple(float(x) for x in body_fitness[i, j, :body_fitness_len[i, j]]),
                              age=int(ints["age"][i, j]))
                       for j in range(pop)]
        reps.append(rep)
    return generation, reps, logs


def refuse_legacy(out: Path) -> None:
    """The pickle checkpoints of voxtai before format 1 are never loaded: a pickle can run code."""
    if (out / LEGACY_NAME).exists() and not (out / NAME).exists():
        raise VoxtaiError(f"{out}: holds an old pickle checkpoint ({LEGACY_NAME}), which voxtai no longer "
                          f"loads because a pickle can run code; start the run again in a new directory")
