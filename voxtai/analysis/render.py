"""Gait pictures (paper Fig. 4): a strip of frames at a fixed step interval, and an animation.

Colours follow EvoGym: rigid black, soft grey, horizontal actuator orange, vertical actuator blue;
an actuator is darker the more it is contracted (volume below rest) and lighter when expanded.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402
from matplotlib import animation  # noqa: E402
from matplotlib.collections import PolyCollection  # noqa: E402

from voxtai.control.controllers import Architecture  # noqa: E402
from voxtai.errors import VoxtaiError  # noqa: E402
from voxtai.evolve.config import load_config  # noqa: E402
from voxtai.evolve.episodes import EpisodeConfig, run_episodes, task_architecture  # noqa: E402
from voxtai.sim.body import ACTUATORS, FIXED, H_ACT, RIGID, SOFT, V_ACT, validate_body  # noqa: E402
from voxtai.sim.mesh import VOXEL_SIZE  # noqa: E402
from voxtai.sim.simulator import BatchSim  # noqa: E402
from voxtai.sim.tasks import DEFAULT_TASK  # noqa: E402

BASE_COLOURS = {RIGID: (0.0, 0.0, 0.0), SOFT: (0.6, 0.6, 0.6), H_ACT: (0.99, 0.55, 0.15), V_ACT: (0.2, 0.45, 0.9),
                FIXED: (0.8, 0.8, 0.8)}  # fixed voxels of the world's bodies in the terrain's grey
REST_VOLUME = VOXEL_SIZE * VOXEL_SIZE


@dataclass
class Gait:
    """Voxel corner polygons over an episode, every `stride` env steps."""

    steps: np.ndarray  # (F,) env step of each frame
    polygons: np.ndarray  # (F, n_voxels, 4, 2) sim units, corners TL, TR, BR, BL: the robot's voxels,
    # then those of the world's other bodies (a carried package, a beam)
    volumes: np.ndarray  # (F, n_voxels)
    materials: np.ndarray  # (n_voxels,)
    terrain: np.ndarray  # (n_terrain_voxels, 4, 2) the task's fixed terrain, same corner order
    task: str = DEFAULT_TASK


def record_gait(body: np.ndarray, controller: str, genome: torch.Tensor, steps: int = 500,
                precision: str = "f64", task: str = DEFAULT_TASK) -> Gait:
    """Run one episode of `task` and keep every voxel's corners at each control step (every 4 env
    steps); `steps` is Walker-v0's episode length (other tasks run their own)."""
    sim = BatchSim([body], names=["rendered body"], precision=precision, task=task)
    n_vox = sim.scenes[0].mesh.n_voxels
    frames, volumes, at = [], [], []

    def keep(s: BatchSim) -> None:
        if not at or int(s.steps[0]) != at[-1]:  # a finished robot stops adding frames
            frames.append(s.voxel_corners(s.pos)[0, :n_vox].double().numpy().copy())
            volumes.append(s.voxel_volume()[0, :n_vox].double().numpy().copy())
            at.append(int(s.steps[0]))

    keep(sim)  # the reset state, step 0
    arch = task_architecture(controller, task)
    config = EpisodeConfig(controller, steps=steps, precision=precision, task=task)
    run_episodes(sim, arch, arch.check(genome)[:1], config, keep)
    terrain = [t.mesh.pos[t.mesh.voxel_points] for t in sim.world.terrain]
    return Gait(np.array(at), np.stack(frames), np.stack(volumes), sim.scenes[0].mesh.voxel_material.copy(),
                np.concatenate(terrain) if terrain else np.zeros((0, 4, 2)), task)


def run_settings(source: Path) -> dict:
    """record_gait's task, episode length and precision from the run a genome file or run directory
    belongs to (its config.toml), or the defaults for a loose genome file."""
    source = Path(source)
    config = source / "config.toml" if source.is_dir() else source.parent.parent / "config.toml"
    if not config.exists():
        return {}
    c = load_config(config)
    return {"task": c.task, "steps": c.episode_steps, "precision": c.precision}


def voxel_colours(materials: np.ndarray, volumes: np.ndarray) -> np.ndarray:
    """RGB per voxel; actuators scaled by volume / rest (0.6 .. 1.6 maps dark .. light)."""
    colours = np.array([BASE_COLOURS[int(m)] for m in materials], dtype=float)
    actuator = np.isin(materials, ACTUATORS)
    shade = np.clip((volumes / REST_VOLUME - 0.6) / 1.0, 0.0, 1.0)  # 0 contracted .. 1 expanded
    factor = 0.45 + 0.75 * shade
    colours[actuator] = np.clip(colours[actuator] * factor[actuator, None], 0, 1)
    return colours


def frame_indices(gait: Gait, interval: int) -> np.ndarray:
    """Frames at env steps 0, interval, 2 interval, ... (as recorded, every 4th step)."""
    wanted = np.arange(0, gait.steps[-1] + 1, interval)
    return np.unique([int(np.argmin(np.abs(gait.steps - w))) for w in wanted])


def draw_strip(ax, gait: Gait, interval: int) -> int:
    """Overlay frames every `interval` steps on `ax`, older ones fainter, moving left to right."""
    picks = frame_indices(gait, interval)
    for n, f in enumerate(picks):
        alpha = 0.25 + 0.75 * (n + 1) / len(picks)
        poly = PolyCollection(gait.polygons[f], facecolors=voxel_colours(gait.materials, gait.volumes[f]),
                              edgecolors="white", linewidths=0.3, alpha=alpha)
        ax.add_collection(poly)
    _frame_axes(ax, gait, picks)
    return len(picks)


def gait_strip(gait: Gait, path: Path, interval: int = 50) -> int:
    fig, ax = plt.subplots(figsize=(10, 2.4))
    frames = draw_strip(ax, gait, interval)
    ax.set_title(f"{gait.task} gait: {frames} frames, every {interval} steps")
    fig.savefig(path, dpi=150, bbox_inches="tight")
    plt.close(fig)
    return frames


def best_champions(run_dirs: list[Path], count: int) -> list[Path]:
    """The `count` fittest final champions (last saved genome of each repetition) among the runs."""
    from voxtai.experiments.transfer import saved_generations

    found = []
    for run in run_dirs:
        saved = saved_generations(run) if (run / "genomes").is_dir() else []
        if saved:
            for path in sorted((run / "genomes").glob(f"rep*_gen{saved[-1]:05d}.npz")):
                with np.load(path, allow_pickle=False) as d:
                    found.append((float(d["fitness"]), str(path), path))
    return [p for _, _, p in sorted(found, key=lambda t: (-t[0], t[1]))[:count]]


def champion_strips(run_dirs: list[Path], out: Path, count: int = 3, interval: int = 50) -> list[Path]:
    """The paper's Fig. 4: gait strips of the fittest champions (PNG and PDF); none if no genomes."""
    champions = best_champions(run_dirs, count)
    if not champions:
        return []
    fig, axes = plt.subplots(len(champions), 1, figsize=(10, 2.2 * len(champions)), squeeze=False)
    for ax, path in zip(axes[:, 0], champions):
        body, controller, genome = load_individual(path, None, 0)
        settings = run_settings(path)
        gait = record_gait(body, controller, genome, **settings)
        task = settings.get("task", DEFAULT_TASK)
        with np.load(path, allow_pickle=False) as d:
            label = (f"{'' if task == DEFAULT_TASK else task + ' '}{path.parent.parent.name} rep {int(d['rep'])}, "
                     f"gen {int(d['generation'])}: fitness {float(d['fitness']):.2f}")
        draw_strip(ax, gait, interval)
        ax.set_title(label, fontsize=9)
    fig.suptitle(f"Fig. 4: the {len(champions)} fittest co-optimised champions, frames every {interval} steps")
    fig.tight_layout()
    out.mkdir(parents=True, exist_ok=True)
    made = [out / "fig4_gaits.png", out / "fig4_gaits.pdf"]
    for p in made:
        fig.savefig(p, dpi=150, bbox_inches="tight")
    plt.close(fig)
    return made


def _frame_axes(ax, gait: Gait, picks) -> None:
    pts = gait.polygons[picks].reshape(-1, 2)
    pad = 2 * VOXEL_SIZE
    ax.set_xlim(min(pts[:, 0].min(), 0) - pad, pts[:, 0].max() + pad)
    ax.set_ylim(min(pts[:, 1].min() - pad, 0), max(pts[:, 1].max(), 6 * VOXEL_SIZE) + pad)
    ax.add_collection(PolyCollection(gait.terrain, facecolors="0.8", edgecolors="0.7", linewidths=0.3, zorder=0))
    ax.set_aspect("equal")
    ax.set_xlabel("x (sim units; voxel = 0.1)")
    ax.set_yticks([])


def gait_animation(gait: Gait, path: Path, fps: int = 25) -> int:
    fig, ax = plt.subplots(figsize=(8, 2.4))
    _frame_axes(ax, gait, np.arange(len(gait.steps)))
    poly = PolyCollection(gait.polygons[0], edgecolors="white", linewidths=0.3)
    ax.add_collection(poly)
    title = ax.set_title("")

    def draw(f):
        poly.set_verts(gait.polygons[f])
        poly.set_facecolor(voxel_colours(gait.materials, gait.volumes[f]))
        title.set_text(f"{gait.task}, step {gait.steps[f]}")
        return poly, title

    anim = animation.FuncAnimation(fig, draw, frames=len(gait.steps), blit=False)
    anim.save(path, writer=animation.PillowWriter(fps=fps))
    plt.close(fig)
    return len(gait.steps)


def load_individual(source: Path, generation: int | None, rep: int) -> tuple[np.ndarray, str, torch.Tensor]:
    """(body, controller, genome) from a run directory (best of `rep` at `generation`, default the
    last saved) or from a saved genome file (genomes/*.npz)."""
    source = Path(source)
    if source.is_dir():
        from voxtai.experiments.transfer import saved_generations

        saved = saved_generations(source) if (source / "genomes").is_dir() else []
        if not saved:
            raise VoxtaiError(f"{source}: not a run directory with saved genomes")
        g = saved[-1] if generation is None else generation
        if g not in saved:
            raise VoxtaiError(f"{source}: generation {g} was not saved; saved: {saved}")
        source = source / "genomes" / f"rep{rep:03d}_gen{g:05d}.npz"
        if not source.exists():
            raise VoxtaiError(f"{source}: no such repetition in this run")
    if not source.exists():
        raise VoxtaiError(f"{source}: no such genome file")
    try:
        with np.load(source, allow_pickle=False) as d:
            bodies, controller, genome = d["bodies"], str(d["controller"]), d["genome"]
    except (KeyError, ValueError, OSError, EOFError, AttributeError) as exc:
        raise VoxtaiError(f"{source}: not a voxtai genome file (an .npz from a run's genomes/ folder: "
                          f"{type(exc).__name__})") from None
    if bodies.ndim != 3 or len(bodies) < 1:
        raise VoxtaiError(f"{source}: 'bodies' has shape {bodies.shape}, expected (n, 5, 5)")
    body = validate_body(bodies[0], f"{source} body", shape=(5, 5))
    if genome.dtype.kind not in "iuf" or genome.ndim != 1:
        raise VoxtaiError(f"{source}: 'genome' must be a flat vector of numbers, got {genome.dtype} {genome.shape}")
    return body, Architecture(controller).kind, torch.from_numpy(genome.astype(np.float64))
