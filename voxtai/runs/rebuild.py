"""A run's state rebuilt from its logs, for a run directory that has no checkpoint (a published
copy: config.toml, fitness.csv, genealogy.csv.xz or .gz and the last genomes).

The evolution is replayed with every individual's logged fitness in place of its episode: each
draw (bodies, controllers, newcomers, selection) comes from the repetition's own generators in
the same order, so the population, the generators' states and the saved genomes come out as the
run that wrote the logs had them, in seconds where the episodes took hours. Every replayed
generation is checked against its log rows, text for text (ids, parents, bodies, fitness,
survival), and every saved genome found against the replayed one, so logs of another run or
configuration are refused instead of continued.
"""

from __future__ import annotations

import csv
import io
import numpy as np

from voxtai.errors import VoxtaiError
from voxtai.evolve.evolution import Member, Repetition
from voxtai.files import atomic_write, packed_log, unpack_log
from voxtai.runs.logs import FITNESS_HEADER, GENEALOGY_HEADER, fitness_rows, genealogy_rows, genome_name


def _lines(data: bytes) -> list[bytes]:
    """The complete lines of a log (a last line cut by a kill is not one)."""
    lines = data.splitlines(keepends=True)
    return lines[:-1] if lines and not lines[-1].endswith(b"\n") else lines


def _csv(rows: list[list]) -> bytes:
    buf = io.StringIO(newline="")
    csv.writer(buf).writerows(rows)  # as the run appends them
    return buf.getvalue().encode()


def _same_arrays(path, data: bytes) -> bool:
    with np.load(path, allow_pickle=False) as a, np.load(io.BytesIO(data), allow_pickle=False) as b:
        return a.files == b.files and all(np.array_equal(a[k], b[k]) for k in a.files)


def rebuild(run) -> tuple[int, list[Repetition]]:
    """(last generation, repetitions) replayed from the logs of `run` (a runner.Run), or (-1, []) when they hold
    no complete generation. Leaves the directory as the run had it at that generation: logs cut
    after it, genealogy.csv uncompressed and the saved genomes it implies (the caller adds the
    checkpoint). Nothing is written until every generation has replayed to its rows and every
    saved genome found is the replayed one: logs that do not replay are refused unchanged."""
    out, cfg = run.out, run.config
    plain = out / "genealogy.csv"
    packed = packed_log(plain)  # the published form
    fitness_path = out / "fitness.csv"
    if not fitness_path.exists() or not (plain.exists() or packed.exists()):
        return -1, []
    genealogy = _lines(plain.read_bytes() if plain.exists() else unpack_log(packed))
    fitness = _lines(fitness_path.read_bytes())
    for log, header, path in ((genealogy, GENEALOGY_HEADER, plain if plain.exists() else packed),
                              (fitness, FITNESS_HEADER, fitness_path)):
        if not log or log[0].decode(errors="replace").rstrip("\r\n") != ",".join(header):
            raise VoxtaiError(f"{path}: not a {path.name.split('.')[0]} log of this voxtai (its header differs)")
    per_generation = [cfg.population] + [cfg.population + cfg.newcomers] * cfg.total_generations
    last = min(len(fitness[1:]) // cfg.reps, cfg.total_generations + 1) - 1
    born_rows = np.cumsum([cfg.reps * n for n in per_generation[:last + 1]])
    while last >= 0 and born_rows[last] > len(genealogy) - 1:
        last -= 1
    if last < 0:
        return -1, []

    reps = run.new_repetitions()
    why = "so the run cannot be rebuilt from them"
    missing: dict = {}  # saved genomes the logs imply and the directory lacks, written once all replay
    g_at, f_at = 1, 1  # line indices after the headers
    for generation in range(last + 1):
        size = cfg.reps * per_generation[generation]
        logged = genealogy[g_at:g_at + size]

        def logged_fitness(batches: list[list[Member]]) -> None:
            for m, line in zip((m for b in batches for m in b), logged):
                row = line.decode(errors="replace").rstrip("\r\n").split(",")
                try:
                    m.fitness = float(row[5])
                    m.body_fitness = tuple(float(x) for x in row[9].split(";")) if row[9] else ()
                except (IndexError, ValueError):
                    raise VoxtaiError(f"{plain if plain.exists() else packed}: generation {generation} holds a row "
                                      f"that is not a genealogy row ({line[:80]!r}), {why}") from None

        batches, survived, _ = run.evolution.generation(reps, generation, logged_fitness)
        born = _csv([r for rep, b, s in zip(reps, batches, survived) for r in genealogy_rows(rep, b, s)])
        if born != b"".join(logged):
            raise VoxtaiError(f"{plain if plain.exists() else packed}: generation {generation} does not replay "
                              f"to its rows under {out / 'config.toml'} (another run's log, or edited), {why}")
        if _csv(fitness_rows(generation, reps)) != b"".join(fitness[f_at:f_at + cfg.reps]):
            raise VoxtaiError(f"{fitness_path}: generation {generation} differs from the replayed population, {why}")
        g_at, f_at = g_at + size, f_at + cfg.reps
        if run.saves(generation):
            for rep in reps:
                path = out / "genomes" / genome_name(rep.index, generation)
                data = run.champion_bytes(rep, generation)
                if not path.exists():
                    missing[path] = data
                elif not _same_arrays(path, data):
                    raise VoxtaiError(f"{path}: differs from the champion the logs replay to, {why}")
    for path, data in missing.items():
        atomic_write(path, data)
    atomic_write(fitness_path, b"".join(fitness[:f_at]))
    atomic_write(plain, b"".join(genealogy[:g_at]))
    packed.unlink(missing_ok=True)  # the plain log holds it now
    return last, reps
