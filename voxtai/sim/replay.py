"""Replay recorded action sequences in one batch and judge them against EvoGym's recordings.

A case file (`tests/data/walker_*.npz`, `tests/data/tasks/*.npz` and `tests/data/objects/*.npz`,
formats in their REFERENCE.md) holds `body` and `actions` (T, n_actuators), optionally a `task`
(default Walker-v0), optionally the task's `draws` at reset, and optionally EvoGym's `pos`,
`pos_<body>` for the world's other bodies, `obs`, `ens_envelope`, `ens_final_com_x` and
`ens_steps`. The parity criterion is the reference README's:
  short horizon: every point of every simulated body within 1e-6 grid units of EvoGym (and every
                 observation entry within 1e-6, where recorded) for the first half of the steps
                 before chaos onset (first step where the re-run envelope exceeds 1e-6);
  long horizon:  final COM x inside the widened range of EvoGym and its re-runs, and an
                 episode length within 3 steps of theirs.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from voxtai.sim.body import ACTUATORS, validate_body
from voxtai.errors import VoxtaiError
from voxtai.files import atomic_write, npz_bytes
from voxtai.sim.mesh import VOXEL_SIZE
from voxtai.sim.simulator import BatchSim
from voxtai.sim.tasks import TaskRun, get_task
from voxtai.sim.tasks.draws import check_draw, padded

SHORT_TOLERANCE = 1e-6  # grid units
ONSET_THRESHOLD = 1e-6
LENGTH_TOLERANCE = 3
RANGE_MARGIN = 0.02  # grid units


@dataclass
class Case:
    name: str
    body: np.ndarray
    actions: np.ndarray
    reference: dict[str, np.ndarray]
    task: str = "Walker-v0"


@dataclass
class Trajectory:
    pos: np.ndarray  # (T+1, 2, n_points) grid units
    vel: np.ndarray
    reward: np.ndarray  # (T,)
    done: np.ndarray  # (T,) bool: terminated (goal, fall, instability), not the time limit
    obs: np.ndarray | None = None  # (T+1, n_obs) the task's observation vectors
    bodies: dict[str, np.ndarray] | None = None  # name -> (T+1, 2, n) the world's other bodies' points
    draws: np.ndarray | None = None  # what the task drew (or was given) at reset

    @property
    def steps(self) -> int:
        return len(self.reward)

    @property
    def final_com_x(self) -> float:
        return float(self.pos[-1, 0].mean())


@dataclass
class Parity:
    horizon: int  # steps checked by the short-horizon criterion
    short_error: float  # max point error over those steps (grid units)
    obs_error: float  # max observation error over those steps (0 when none was recorded)
    final_com_x: float
    com_range: tuple[float, float]  # EvoGym's widened range
    steps: int
    reference_steps: tuple[int, int]  # min and max of EvoGym's episode lengths
    terminated: bool  # the episode ended by termination (goal or instability), not by running out
    reference_terminated: bool

    @property
    def short_ok(self) -> bool:
        return self.short_error <= SHORT_TOLERANCE and self.obs_error <= SHORT_TOLERANCE

    @property
    def com_ok(self) -> bool:
        return self.com_range[0] <= self.final_com_x <= self.com_range[1]

    @property
    def length_ok(self) -> bool:
        lo, hi = self.reference_steps
        return lo - LENGTH_TOLERANCE <= self.steps <= hi + LENGTH_TOLERANCE

    @property
    def long_ok(self) -> bool:
        return self.com_ok and self.length_ok and self.terminated == self.reference_terminated


# The recorded fields a case may carry, by their number of dimensions (see tests/data/REFERENCE.md).
REFERENCE_NDIM = {"pos": 3, "vel": 3, "obs": 2, "reward": 1, "done": 1, "terminated": 1, "truncated": 1,
                  "ens_envelope": 1, "ens_final_com_x": 1, "ens_steps": 1}


def load_case(path: str | Path, task: str | None = None) -> Case:
    """A case file; `task` applies when the file names none, and must agree when it does."""
    path = Path(path)
    if not path.exists():
        raise VoxtaiError(f"{path}: no such case file")
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
    except Exception as exc:
        raise VoxtaiError(f"{path}: not a readable .npz case file ({exc})") from None
    for key in ("body", "actions"):
        if key not in arrays:
            raise VoxtaiError(f"{path}: the case has no {key!r} array")
    for key, a in arrays.items():
        if key.startswith("pos_") and (a.ndim != 3 or a.shape[1] != 2 or a.dtype.kind not in "iuf"):
            raise VoxtaiError(f"{path.stem}: {key!r} has shape {a.shape}; expected (T+1, 2, n_points) numbers")
    name = path.stem
    body = validate_body(arrays["body"], name)
    for key, ndim in REFERENCE_NDIM.items():
        a = arrays.get(key)
        if a is not None and (a.ndim != ndim or a.dtype.kind not in "biuf" or (ndim == 3 and a.shape[1] != 2)
                              or len(a) == 0):
            raise VoxtaiError(f"{name}: {key!r} has shape {a.shape} and dtype {a.dtype}; expected a "
                              f"non-empty {ndim}-D numeric array{' (T+1, 2, n_points)' if ndim == 3 else ''}")
    if arrays["actions"].dtype.kind not in "iuf":
        raise VoxtaiError(f"{name}: actions must be numbers, got {arrays['actions'].dtype} values")
    actions = np.asarray(arrays["actions"], dtype=np.float64)
    n_act = int(np.isin(body, ACTUATORS).sum())
    if actions.ndim != 2 or actions.shape[1] != n_act or len(actions) == 0:
        raise VoxtaiError(f"{name}: actions have shape {actions.shape}, expected (T, {n_act}) with T >= 1")
    if np.isnan(actions).any():
        raise VoxtaiError(f"{name}: actions contain NaN")
    reference = {k: v for k, v in arrays.items() if k not in ("body", "actions", "task")}
    own = str(arrays["task"]) if "task" in arrays else None
    if own is not None and task is not None and own != task:
        raise VoxtaiError(f"{name}: the case was recorded on {own}, not {task}")
    task = own or task or "Walker-v0"
    get_task(task)
    _check_lengths(name, reference)
    if "draws" in arrays:
        draws = arrays["draws"]
        if draws.ndim != 1 or (draws.dtype.kind not in "iuf" and draws.size):
            raise VoxtaiError(f"{name}: 'draws' has shape {draws.shape} and dtype {draws.dtype}; expected one row "
                              f"of numbers ({DRAW_NEEDS.get(task, f'{task} draws nothing')})")
        if len(draws):
            check_draw(task, draws, f"{name}: draws")
    return Case(name, body, actions, reference, task)


DRAW_NEEDS = {"Catcher-v0": "Catcher-v0: its package's x and y offsets in voxels",
              "BidirectionalWalker-v0": "BidirectionalWalker-v0: its goal x positions in voxels"}
STEP_FIELDS = ("reward", "done", "terminated", "truncated")  # one row per step; the others one per state


def _check_lengths(name: str, reference: dict[str, np.ndarray]) -> None:
    """The recorded arrays describe one episode: as many states as `pos` (T + 1) and T steps."""
    pos = reference.get("pos")
    if pos is None:
        return
    states = len(pos)
    for key, a in reference.items():
        if key in ("vel", "obs") or key.startswith("pos_") or key in STEP_FIELDS:
            want = states - 1 if key in STEP_FIELDS else states
            if len(a) != want:
                raise VoxtaiError(f"{name}: {key!r} has shape {a.shape}; the case's pos records {states} states, "
                                  f"so {key} needs {want} rows")


def _host(t: torch.Tensor) -> np.ndarray:
    """A float64 numpy copy (a plain .numpy() of a CPU tensor would alias the live state)."""
    return t.detach().to("cpu", torch.float64).numpy().copy()


def replay(cases: list[Case], arch: str = "cpu", precision: str = "f64",
           observe: bool | None = None) -> list[Trajectory]:
    """Run every case's actions, one batch per task; each stops at its end, its termination or its
    task's time limit. Observations are recorded when `observe` (default: for task cases)."""
    out: list[Trajectory | None] = [None] * len(cases)
    for task in dict.fromkeys(c.task for c in cases):
        index = [i for i, c in enumerate(cases) if c.task == task]
        group = [cases[i] for i in index]
        wanted = observe if observe is not None else any("obs" in c.reference for c in group)
        for i, traj in zip(index, _replay_task(group, task, arch, precision, wanted)):
            out[i] = traj
    return out


def _replay_task(cases: list[Case], task: str, arch: str, precision: str, observe: bool) -> list[Trajectory]:
    sim = BatchSim([c.body for c in cases], names=[c.name for c in cases], arch=arch, precision=precision,
                   task=task)
    given = [c.reference.get("draws") for c in cases]
    draws = padded([np.asarray(g, np.float64) for g in given]) if all(g is not None and len(g) for g in given) else None
    run = TaskRun(sim, task, seed=0, draws=draws)
    others = [n for n in sim.scenes[0].names[1:]]
    index = {n: sim.body_points(n) for n in others}
    lengths = np.array([len(c.actions) for c in cases])
    horizon = int(lengths.max())
    width = sim.max_actuators
    schedule = np.zeros((horizon, len(cases), width))
    for r, c in enumerate(cases):
        schedule[: len(c.actions), r, : c.actions.shape[1]] = c.actions
        schedule[len(c.actions):, r, : c.actions.shape[1]] = 1.0  # never run: the robot is halted
    schedule = torch.from_numpy(schedule).to(device=sim.backend.device, dtype=sim.backend.dtype)
    pos, vel = [_host(sim.pos)], [_host(sim.vel)]
    body_pos = {n: [_host(sim.gather_points(sim.pos, index[n]))] for n in others}
    obs = [_host(run.observe())] if observe else []
    rewards, dones = [], []
    ended = np.zeros(len(cases), dtype=bool)
    end_step = lengths.copy()
    for t in range(horizon):
        reward, terminated, truncated = run.step(schedule[t])
        pos.append(_host(sim.pos))
        vel.append(_host(sim.vel))
        for n in others:
            body_pos[n].append(_host(sim.gather_points(sim.pos, index[n])))
        if observe:
            obs.append(_host(run.observe()))
        rewards.append(_host(reward))
        dones.append(terminated.cpu().numpy())
        done = run.ended.cpu().numpy()
        newly = done & ~ended
        end_step[newly] = t + 1
        ended |= done
        out_of_actions = (lengths == t + 1) & ~ended
        if out_of_actions.any():
            sim.halt(torch.from_numpy(out_of_actions).to(sim.backend.device))
            ended |= out_of_actions
        if ended.all():
            break
    pos_a, vel_a = np.stack(pos), np.stack(vel)
    rew_a, done_a = np.stack(rewards), np.stack(dones)
    obs_a = np.stack(obs) if observe else None
    bodies_a = {n: np.stack(v) for n, v in body_pos.items()}
    sizes = run.obs_size.cpu().numpy()
    out = []
    for r, m in enumerate(sim.meshes):
        steps = int(end_step[r])
        out.append(Trajectory(  # sim units -> grid units
            pos=pos_a[: steps + 1, r, : m.n_points].transpose(0, 2, 1) / VOXEL_SIZE,
            vel=vel_a[: steps + 1, r, : m.n_points].transpose(0, 2, 1) / VOXEL_SIZE,
            reward=rew_a[:steps, r].copy(),
            done=done_a[:steps, r].copy(),
            obs=None if obs_a is None else obs_a[: steps + 1, r, : sizes[r]].copy(),
            bodies={n: a[: steps + 1, r].transpose(0, 2, 1) / VOXEL_SIZE for n, a in bodies_a.items()},
            draws=run.draws[r][~np.isnan(run.draws[r])].copy(),
        ))
    return out


def short_horizon(reference: dict[str, np.ndarray]) -> int:
    """Steps that the short-horizon criterion checks: half the chaos onset, else the episode."""
    steps = len(reference["pos"]) - 1
    envelope = reference.get("ens_envelope")
    if envelope is not None and (envelope > ONSET_THRESHOLD).any():
        return min(int(np.argmax(envelope > ONSET_THRESHOLD)) // 2, steps)
    return steps  # EvoGym never diverges from itself: the whole episode


def parity(case: Case, ours: Trajectory) -> Parity | None:
    """Judge a replay against EvoGym's recording; None when the case holds no recording."""
    ref = case.reference
    if "pos" not in ref:
        return None
    ref_pos = ref["pos"]
    common = min(short_horizon(ref), len(ours.pos) - 1)
    if ours.pos.shape[2] != ref_pos.shape[2]:
        raise VoxtaiError(f"{case.name}: EvoGym recorded {ref_pos.shape[2]} points, the mesh has {ours.pos.shape[2]}")
    short_error = float(np.abs(ours.pos[: common + 1] - ref_pos[: common + 1]).max())
    for body, points in (ours.bodies or {}).items():
        theirs = ref.get(f"pos_{body}")
        if theirs is not None:
            if theirs.shape[2] != points.shape[2]:
                raise VoxtaiError(f"{case.name}: EvoGym recorded {theirs.shape[2]} points of {body}, ours has "
                                  f"{points.shape[2]}")
            short_error = max(short_error, float(np.abs(points[: common + 1] - theirs[: common + 1]).max()))
    obs_error = 0.0
    if "obs" in ref and ours.obs is not None:
        if ours.obs.shape[1] != ref["obs"].shape[1]:
            raise VoxtaiError(f"{case.name}: EvoGym's observation has {ref['obs'].shape[1]} entries, ours "
                              f"{ours.obs.shape[1]}")
        obs_error = float(np.abs(ours.obs[: common + 1] - ref["obs"][: common + 1]).max())
    finals = [float(ref_pos[-1, 0].mean())] + [float(x) for x in ref.get("ens_final_com_x", [])]
    lo, hi = min(finals), max(finals)
    widen = (hi - lo) / 2 + RANGE_MARGIN
    lengths = [len(ref_pos) - 1] + [int(s) for s in ref.get("ens_steps", [])]
    return Parity(
        horizon=common,
        short_error=short_error,
        obs_error=obs_error,
        final_com_x=ours.final_com_x,
        com_range=(lo - widen, hi + widen),
        steps=ours.steps,
        reference_steps=(min(lengths), max(lengths)),
        terminated=bool(ours.done[-1]) if ours.steps else False,
        reference_terminated=bool(ref.get("terminated", ref.get("done", [False]))[-1]),
    )


def save_trajectory(path: Path, ours: Trajectory) -> None:
    extra = {} if ours.obs is None else {"obs": ours.obs}
    extra.update({f"pos_{name}": points for name, points in (ours.bodies or {}).items()})
    if ours.draws is not None and len(ours.draws):
        extra["draws"] = ours.draws
    atomic_write(path, npz_bytes(pos=ours.pos, vel=ours.vel, reward=ours.reward, done=ours.done, **extra))
