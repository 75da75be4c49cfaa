"""Tasks in the study's machinery: controller inputs, fitness, configs and study files."""

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from voxtai.cli import app
from voxtai.sim.body import named_body
from voxtai.evolve.config import RunConfig, from_dict, to_toml
from voxtai.control.controllers import init_genomes
from voxtai.evolve.episodes import EpisodeConfig, Individual, evaluate, run_episodes, task_architecture
from voxtai.errors import VoxtaiError
from voxtai.control.observations import INPUTS
from voxtai.sim.simulator import BatchSim
from voxtai.study import load_study
from voxtai.sim.tasks import TaskRun, world_inputs


def test_world_inputs_per_task():
    assert world_inputs("Walker-v0") == 0
    assert world_inputs("UpStepper-v0") == 11  # floor, sight distance 5
    assert world_inputs("Climber-v2") == 7  # ceiling, sight distance 3
    assert world_inputs("Jumper-v0") == 5
    assert task_architecture("modular", "UpStepper-v0").inputs == INPUTS + 11


def test_task_fitness_is_the_summed_reward_and_the_episode_the_tasks():
    config = EpisodeConfig(controller="modular", task="Climber-v0")
    arch = task_architecture("modular", "Climber-v0")
    genome = init_genomes(arch, 1, torch.Generator().manual_seed(3))[0]
    result = evaluate([Individual([named_body("worm")], genome)], config)
    sim = BatchSim([named_body("worm")], task="Climber-v0")
    _, _, run = run_episodes(sim, arch, genome[None], config)
    assert result.steps[0, 0] == 400 == int(run.steps[0])  # Climber-v0's max_episode_steps
    assert result.fitness[0] == float(run.total_reward[0])
    dy = float(sim.pos[0, :, 1].mean() - sim.topology.rest_pos[0, : sim.meshes[0].n_points, 1].mean())
    assert result.fitness[0] == pytest.approx(dy, abs=1e-9)  # Climber-v0 rewards the COM's rise


def test_controllers_see_the_terrain_ahead():
    """Same genome, same body, the floor term changed: the world inputs reach the actions."""
    from voxtai.control.bridge import Bridge

    arch = task_architecture("modular", "UpStepper-v0")
    genome = init_genomes(arch, 1, torch.Generator().manual_seed(0))
    sim = BatchSim([named_body("biped")], task="UpStepper-v0")
    run = TaskRun(sim, "UpStepper-v0")
    seen = run.world_inputs()
    assert seen.shape == (1, 11) and torch.equal(seen[0], run.observe()[0, -11:])
    plain, _ = Bridge(sim, arch, genome, world=run.world_inputs)()
    blind, _ = Bridge(sim, arch, genome, world=lambda: torch.zeros_like(seen))()
    assert not torch.equal(plain, blind)


def test_walker_config_files_do_not_change():
    text = to_toml(RunConfig())
    assert "task" not in text
    assert from_dict({}).task == "Walker-v0"  # old config.toml files load as Walker-v0
    assert 'task = "Hurdler-v0"' in to_toml(RunConfig(task="Hurdler-v0"))


def test_unknown_task_in_a_config():
    with pytest.raises(VoxtaiError, match="task = 'Runner-v0': choose one of Walker-v0, UpStepper-v0"):
        from_dict({"task": "Runner-v0"}).validate()


def test_study_file_runs_every_run_per_task(tmp_path):
    study = tmp_path / "s.toml"
    study.write_text('controllers = ["modular"]\ntasks = ["UpStepper-v0", "Climber-v0"]\n[coopt]\nreps = 1\n')
    plan = load_study(study)
    assert [(n, c.task) for n, c in plan.runs] == [("UpStepper-v0/coopt-modular", "UpStepper-v0"),
                                                   ("Climber-v0/coopt-modular", "Climber-v0")]
    study.write_text('tasks = ["Nope-v0"]\n[coopt]\n')
    with pytest.raises(VoxtaiError, match="tasks = \\['Nope-v0'\\]"):
        load_study(study)


def test_body_that_does_not_fit_the_start_area():
    with pytest.raises(VoxtaiError, match="wide: does not fit Climber-v0's start area"):
        BatchSim([np.full((1, 7), 3)], names=["wide"], task="Climber-v0")


def test_a_fixed_run_or_evaluation_on_a_body_that_does_not_fit_names_it_and_makes_nothing(tmp_path):
    """The body the user gave is named (it used to be "individual 0" or "controller"), and a fixed
    run is refused with its configuration, before its directory is made (it used to leave a
    RUNNING directory behind)."""
    out = tmp_path / "run"
    result = CliRunner().invoke(app, ["fixed", "--task", "Climber-v0", "--body", "3333333", "--controller", "modular",
                                      "--reps", "1", "--generations", "1", "--out", str(out)])
    assert result.exit_code == 1 and not out.exists()
    assert "bodies = ['3333333']: the controllers take bodies in one 25-cell box" in result.output
    result = CliRunner().invoke(app, ["evaluate", "--task", "Climber-v0", "--body", "biped", "--body", "3333333",
                                      "--controller", "modular"])
    assert result.exit_code == 1 and "--body 3333333: does not fit Climber-v0's start area" in result.output
    result = CliRunner().invoke(app, ["fixed", "--body", "biped", "--body", "3333/3333", "--controller", "global",
                                      "--reps", "1", "--generations", "1", "--out", str(out)])
    assert result.exit_code == 1 and not out.exists()
    assert "one 25-cell box (5x5), all of one shape; got shapes 2x4, 5x5" in result.output


def test_hull_area_ignores_collinear_and_repeated_points():
    from voxtai.sim.tasks.measures import hull_area

    square = [[0, 0], [2, 0], [1, 0], [2, 2], [0, 2], [0, 1], [1, 1], [2, 2], [1, 2]]  # edge midpoints, a repeat
    tri = [[0, 0], [3, 0], [0, 3], [1, 1], [0, 0]] + [[0, 0]] * 4  # padding rows are not read
    p = torch.tensor([square, tri], dtype=torch.float64)
    assert hull_area(p, torch.tensor([9, 5], dtype=torch.int32)).tolist() == [4.0, 4.5]


def test_reset_mask_restarts_only_the_chosen_robots():
    """A vector env's autoreset: the masked robot's steps, total reward, turn count (Flipper-v0's
    memory) and observation are a fresh run's; the other robot goes on untouched."""
    from pathlib import Path

    from voxtai.sim.replay import load_case

    case = load_case(Path(__file__).parent / "data" / "tasks" / "flipper_v0_biped_sine.npz")
    sim = BatchSim([case.body] * 2, task="Flipper-v0")
    run = TaskRun(sim, "Flipper-v0")
    fresh = run.observe()
    for t in range(5):  # EvoGym's biped turns back through the 0 / 2 pi wrap at step 3
        run.step(torch.from_numpy(np.stack([case.actions[t]] * 2)))
    assert run.memory["flips"].tolist() == [-1.0, -1.0]
    before, total = run.observe(), run.total_reward.clone()
    run.reset(torch.tensor([True, False]))
    assert run.steps.tolist() == [0, 5] and run.memory["flips"].tolist() == [0.0, -1.0]
    assert run.total_reward.tolist() == [0.0, float(total[1])]
    after = run.observe()
    assert torch.equal(after[0], fresh[0]) and torch.equal(after[1], before[1])


def test_a_task_run_with_world_inputs_resumes_from_its_checkpoint(tmp_path):
    """Its genomes are longer than Walker-v0's (the task's world inputs, Jumper-v0's floor sight):
    the checkpoint is read with the task's controller, and the resumed run ends as an unbroken one."""
    from voxtai.runs.runner import Run

    short = RunConfig(task="Jumper-v0", reps=1, generations=1, seed=3, population=2, checkpoint_every=1)
    Run.create(tmp_path / "run", short).run()
    run = Run.open(tmp_path / "run")
    assert run.extend(2)
    run.run()
    Run.create(tmp_path / "whole", short.replace(generations=2)).run()
    for name in ("fitness.csv", "genealogy.csv"):
        assert (tmp_path / "run" / name).read_bytes() == (tmp_path / "whole" / name).read_bytes()
