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

from voxtai.body import ACTUATORS, H_ACT, RIGID, SOFT, V_ACT  # noqa: E402
from voxtai.episodes import EpisodeConfig, run_episodes, task_architecture  # noqa: E402
from voxtai.errors import VoxtaiError  # noqa: E402
from voxtai.mesh import VOXEL_SIZE  # noqa: E402
from voxtai.sim import BatchSim  # noqa: E402

BASE_COLOURS = {RIGID: (0.0, 0.0, 0.0), SOFT: (0.6, 0.6, 0.6), H_ACT: (0.99, 0.55, 0.15), V_ACT: (0.2, 0.45, 0.9)}
REST_VOLUME = VOXEL_SIZE * VOXEL_SIZE


@dataclass
class Gait:
    """Voxel corner polygons over an episode, every `stride` env steps."""

    steps: np.ndarray  # (F,) env step of each frame
    polygons: np.ndarray  # (F, n_voxels, 4, 2) sim units, corners TL, TR, BR, BL
    volumes: np.ndarray  # (F, n_voxels)
    materials: np.ndarray  # (n_voxels,)


def record_gait(body: np.ndarray, controller: str, genome: torch.Tensor, steps: int = 500,
                precision: str = "f64", task: str = "Walker-v0") -> Gait:
    """Run one episode on `task` and keep every voxel's corners at each control step (every 4 env
    steps). Only the robot is drawn, not the task's terrain."""
    sim = BatchSim([body], names=["rendered body"], precision=precision, task=task)
    n_vox = sim.meshes[0].n_voxels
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
    return Gait(np.array(at), np.stack(frames), np.stack(volumes), sim.meshes[0].voxel_material.copy())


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


def gait_strip(gait: Gait, path: Path, interval: int = 50) -> int:
    """Overlay frames every `interval` steps, older ones fainter, moving left to right."""
    picks = frame_indices(gait, interval)
    fig, ax = plt.subplots(figsize=(10, 2.4))
    for n, f in enumerate(picks):
        alpha = 0.25 + 0.75 * (n + 1) / len(picks)
        poly = PolyCollection(gait.polygons[f], facecolors=voxel_colours(gait.materials, gait.volumes[f]),
                              edgecolors="white", linewidths=0.3, alpha=alpha)
        ax.add_collection(poly)
    _frame_axes(ax, gait, picks)
    ax.set_title(f"gait: {len(picks)} frames, every {interval} steps")
    fig.savefig(path, dpi=150, bbox_inches="tight")
    plt.close(fig)
    return len(picks)


def _frame_axes(ax, gait: Gait, picks) -> None:
    pts = gait.polygons[picks].reshape(-1, 2)
    pad = 2 * VOXEL_SIZE
    ax.set_xlim(min(pts[:, 0].min(), 0) - pad, pts[:, 0].max() + pad)
    ax.set_ylim(0, max(pts[:, 1].max(), 6 * VOXEL_SIZE) + pad)
    ax.axhspan(0, VOXEL_SIZE, color="0.85", zorder=0)  # the terrain row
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
        title.set_text(f"step {gait.steps[f]}")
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
        from voxtai.transfer import saved_generations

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
        with np.load(source) as d:
            return d["bodies"][0].astype(np.int64), str(d["controller"]), torch.from_numpy(d["genome"])
    except (KeyError, ValueError, OSError) as exc:
        raise VoxtaiError(f"{source}: not a voxtai genome file ({exc})") from None
