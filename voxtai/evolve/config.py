"""Typed run configuration: TOML files, command-line overrides, one-line errors naming the key."""

from __future__ import annotations

import dataclasses
import math
import sys
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from voxtai.sim.backend import ARCHES, PRECISIONS
from voxtai.sim.body import load_body
from voxtai.control.controllers import KINDS, Architecture
from voxtai.evolve.episodes import FITNESS_KINDS
from voxtai.errors import VoxtaiError
from voxtai.files import require_input_file
from voxtai.evolve.mutation import VARIANTS
from voxtai.sim.simulator import MAX_BATCH
from voxtai.sim.worlds import TASK_NAMES

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

EXPERIMENTS = ("coopt", "fixed")
MAX_SEED = 2**63 - 1  # TOML's largest integer; numpy and torch generators take every seed up to it
# Upper bounds on work per run, checked before anything is allocated (the paper: 100 x 16, 5000, 500).
LIMITS = {"reps": 10_000, "population": 10_000, "newcomers": 10_000, "generations": 10_000_000,
          "episode_steps": 1_000_000}


@dataclass
class RunConfig:
    """One evolution study of one controller kind; every repetition runs in the same batch."""

    experiment: str = "coopt"  # coopt: bodies evolve (paper 4.1); fixed: controller only (4.2, 4.3)
    controller: str = "modular"
    bodies: list[str] = field(default_factory=list)  # fixed runs: one = 4.2, several = joint (4.3)
    reps: int = 1
    first_rep: int = 0  # index of this run's first repetition (a group of a larger study)
    generations: int = 100
    seed: int = 1  # repetition k (0-based, global) uses seed + k, so the paper's seeds 1..R by default
    population: int = 16
    newcomers: int = 1
    mc_ratio: float = 0.5  # share of offspring made by body mutation (co-optimisation only)
    controller_sigma: float = 0.1
    body_mutation: str = "code"  # code: failed sweeps accumulate; reject: restart from the parent
    fitness: str = "paper"  # paper: Eq. (1); code: the plain Walker-v0 return
    int_volume_bug: bool = False  # the code's integer volume array on fixed bodies
    code_generations: bool = False  # the code's range(1, G): G - 1 generations
    episode_steps: int = 500
    save_every: int = 50  # best genome of each repetition every this many generations, and the last
    checkpoint_every: int = 50
    arch: str = "cpu"
    precision: str = "f64"
    task: str = "Walker-v0"  # any of `voxtai tasks`; left out of config.toml when it is Walker-v0

    @property
    def total_generations(self) -> int:
        return self.generations - 1 if self.code_generations else self.generations

    def validate(self) -> "RunConfig":
        def bad(key, why):
            raise VoxtaiError(f"config: {key} = {getattr(self, key)!r}: {why}")

        if self.experiment not in EXPERIMENTS:
            bad("experiment", f"choose one of {', '.join(EXPERIMENTS)}")
        if self.controller not in KINDS:
            bad("controller", f"choose {' or '.join(KINDS)}")
        if self.experiment == "fixed" and not self.bodies:
            bad("bodies", "a fixed-morphology run needs at least one body")
        if self.experiment == "coopt" and self.bodies:
            bad("bodies", "co-optimisation grows its own bodies; use experiment = 'fixed'")
        loaded = [load_body(b) for b in self.bodies]  # names, strings or files; each raises its own message
        for key in ("reps", "generations", "population", "episode_steps", "save_every", "checkpoint_every"):
            if getattr(self, key) < 1:
                bad(key, "must be at least 1")
        for key, limit in LIMITS.items():
            if getattr(self, key) > limit:
                bad(key, f"is over the limit of {limit:,}")
        robots = self.reps * (self.population + self.newcomers) * max(1, len(self.bodies))
        if robots > MAX_BATCH:
            bad("reps", f"{self.reps} repetitions of {self.population + self.newcomers} individuals"
                        f"{f' on {len(self.bodies)} bodies' if len(self.bodies) > 1 else ''} make {robots:,} "
                        f"robots per generation, over the simulator's limit of {MAX_BATCH:,}; "
                        f"cut the run into groups with --reps-per-job")
        if self.newcomers < 0:
            bad("newcomers", "must be 0 or more")
        if self.first_rep < 0:
            bad("first_rep", "must be 0 or more")
        if self.seed < 0:
            bad("seed", "must be 0 or more")
        if self.seed + self.first_rep + self.reps - 1 > MAX_SEED:
            bad("seed", f"seed + repetition index must stay at most 2**63 - 1 = {MAX_SEED}")
        if not 0.0 <= self.mc_ratio <= 1.0:
            bad("mc_ratio", "must be between 0 and 1")
        if not 0.0 <= self.controller_sigma < math.inf:
            bad("controller_sigma", "must be a finite number, 0 or more")
        if self.body_mutation not in VARIANTS:
            bad("body_mutation", f"choose one of {', '.join(VARIANTS)}")
        if self.task not in TASK_NAMES:
            bad("task", f"choose one of {', '.join(TASK_NAMES)}")
        net = Architecture(self.controller)
        shapes = sorted({body.shape for body in loaded})
        if loaded and not net.takes(shapes):  # what the evaluation would refuse, before a run directory is made
            # (every task's start area takes any 5x5 body, so this also keeps them clear of terrain)
            bad("bodies", f"the controllers take bodies in one {net.cells}-cell box (5x5), all of one shape; got "
                          f"shapes {', '.join(f'{r}x{c}' for r, c in shapes)}")
        if self.fitness not in FITNESS_KINDS:
            bad("fitness", f"choose {' or '.join(FITNESS_KINDS)}")
        if self.task != "Walker-v0" and self.fitness != "paper":
            bad("fitness", f"is Walker-v0's; {self.task} scores its summed task reward")
        if self.arch not in ARCHES:
            bad("arch", f"choose {' or '.join(ARCHES)}")
        if self.precision not in PRECISIONS:
            bad("precision", f"choose {' or '.join(PRECISIONS)}")
        if self.total_generations < 1:
            bad("generations", "code_generations leaves no generation to run")
        return self

    def starts(self, other: "RunConfig") -> bool:
        """A run of this configuration is the beginning of a run of `other`: the same run, or one
        that `other` continues to more generations (every generation's draws are the same)."""
        return self == other or (self.generations < other.generations
                                 and self.replace(generations=other.generations) == other)

    def replace(self, **changes: Any) -> "RunConfig":
        """A copy with `changes` applied (None values are ignored), type-checked."""
        data = dataclasses.asdict(self)
        data.update({k: v for k, v in changes.items() if v is not None})
        return from_dict(data, "override")


def _check_type(key: str, value: Any, default: Any, source: str) -> Any:
    expected = type(default)
    if expected is bool:
        ok = isinstance(value, bool)
    elif expected is int:
        ok = isinstance(value, int) and not isinstance(value, bool)
    elif expected is float:
        ok = isinstance(value, (int, float)) and not isinstance(value, bool)
        value = float(value) if ok else value
    elif expected is list:
        ok = isinstance(value, list) and all(isinstance(v, str) for v in value)
    else:
        ok = isinstance(value, expected)
    if not ok:
        raise VoxtaiError(f"{source}: {key} = {value!r}: expected {expected.__name__}")
    return value


def from_dict(data: dict[str, Any], source: str = "config") -> RunConfig:
    defaults = RunConfig()
    known = {f.name for f in fields(RunConfig)}
    unknown = sorted(set(data) - known)
    if unknown:
        raise VoxtaiError(f"{source}: unknown key(s) {', '.join(unknown)}; known: {', '.join(sorted(known))}")
    values = {k: _check_type(k, v, getattr(defaults, k), source) for k, v in data.items()}
    return RunConfig(**values).validate()


MAX_TOML_BYTES = 1 << 20


def read_toml(path: Path, what: str = "config") -> dict[str, Any]:
    """A TOML file as a dict, or a one-line error naming the file."""
    path = require_input_file(path, f"{what} file", MAX_TOML_BYTES)
    try:
        return tomllib.loads(path.read_bytes().decode("utf-8"))
    except UnicodeDecodeError:
        raise VoxtaiError(f"{path}: not UTF-8 text (a {what} file is TOML)") from None
    except tomllib.TOMLDecodeError as exc:
        raise VoxtaiError(f"{path}: not valid TOML ({exc})") from None


EXTENDED = "extended"  # config.toml's record of a run's extensions, one [[extended]] table each
MACHINE = "machine"  # and of the machines it computed on, one [[machine]] table each (runs/machine.py)


@dataclass(frozen=True)
class Extension:
    """A run carried from one length to a longer one (`voxtai coopt --resume --generations N`)."""

    from_generations: int
    to_generations: int
    at: str  # when, UTC, ISO 8601


@dataclass(frozen=True)
class MachineRecord:
    """A machine that computed a run from `from_generation` on (until a later record's)."""

    from_generation: int
    arithmetic: int  # runs/machine.py: ARITHMETIC
    cpu: str
    architecture: str  # x86_64, aarch64, ...
    isa: str  # the instruction sets libraries choose their code by
    python: str
    torch: str
    taichi: str
    numpy: str
    code: str = ""  # voxtai's commit (runs/machine.py: voxtai_code); "" in records made before runs kept it


OPTIONAL_FIELDS = {"code"}  # record fields that older config.toml files lack


@dataclass
class History:
    """What config.toml records besides the configuration: extensions and machines, oldest first."""

    extensions: list[Extension] = field(default_factory=list)
    machines: list[MachineRecord] = field(default_factory=list)

    def arithmetic_at(self, generation: int) -> int:
        """The arithmetic generation `generation` was (or will be) computed in: the last record's
        that covers it; 1 for a run from before runs recorded their machines."""
        covering = [m for m in self.machines if m.from_generation <= generation]
        return covering[-1].arithmetic if covering else 1

    @property
    def last_machine(self) -> MachineRecord | None:
        return self.machines[-1] if self.machines else None


def _tables(data: dict[str, Any], key: str, kind: type, source: str) -> list:
    """config.toml's [[key]] tables as `kind` records, each field of its declared type."""
    value = data.pop(key, [])
    want = {f.name: f.type for f in fields(kind)}
    needed = set(want) - OPTIONAL_FIELDS
    if not isinstance(value, list) or not all(isinstance(e, dict) and needed <= set(e) <= set(want) for e in value):
        optional = [k for k in want if k not in needed]
        raise VoxtaiError(f"{source}: [[{key}]] entries need {', '.join(k for k in want if k in needed)}"
                          + (f" and may have {', '.join(optional)}" if optional else "") + ", nothing else")
    out = []
    for e in value:
        for k, t in ((k, t) for k, t in want.items() if k in e):
            if not (isinstance(e[k], int) and not isinstance(e[k], bool) if t == "int" else isinstance(e[k], str)):
                raise VoxtaiError(f"{source}: [[{key}]] {e!r}: {k} must be {'an integer' if t == 'int' else 'a string'}")
        out.append(kind(**e))
    return out


def _history(data: dict[str, Any], source: str) -> History:
    history = History(_tables(data, EXTENDED, Extension, source), _tables(data, MACHINE, MachineRecord, source))
    for e in history.extensions:
        if not 0 < e.from_generations < e.to_generations:
            raise VoxtaiError(f"{source}: [[{EXTENDED}]] {e!r}: from_generations < to_generations, and a time")
    if any(m.from_generation < 0 for m in history.machines):
        raise VoxtaiError(f"{source}: [[{MACHINE}]] from_generation must be 0 or more")
    return history


def load_config(path: Path) -> RunConfig:
    return load_config_history(path)[0]


def load_config_history(path: Path) -> tuple[RunConfig, History]:
    """A run's configuration and its history (the extensions that brought it to its length, the
    machines that computed it)."""
    data = read_toml(path)
    history = _history(data, str(path))
    return from_dict(data, str(path)), history


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return repr(v)


def to_toml(config: RunConfig, history: History | None = None) -> str:
    lines = []
    for f in fields(RunConfig):
        v = getattr(config, f.name)
        if f.name == "task" and v == f.default:  # Walker-v0 runs keep their config.toml as it was
            continue
        lines.append(f"{f.name} = {_toml_value(v)}")
    history = history or History()
    for e in history.extensions:
        lines += ["", f"[[{EXTENDED}]]", f"from_generations = {e.from_generations}",
                  f"to_generations = {e.to_generations}", f'at = "{e.at}"']
    for m in history.machines:
        lines += ["", f"[[{MACHINE}]]"] + [f"{f.name} = {_toml_value(getattr(m, f.name))}" for f in fields(m)]
    return "\n".join(lines) + "\n"
