"""voxtai.envs against its real clients: gymnasium's checker and SyncVectorEnv, EvoGym's recorded
observations, stable-baselines3 PPO, cma and EvoTorch (the last three from the `rl` extra)."""

from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.vector import AutoresetMode
from gymnasium.vector.utils import batch_space

import voxtai.envs as ve
from voxtai.sim.replay import load_case, short_horizon
from voxtai.sim.tasks import TASKS

DATA = Path(__file__).parent / "data"
TASK_CASES = sorted((DATA / "tasks").glob("walker_v0_*.npz"))
ALL_TASK_CASES = sorted((DATA / "tasks").glob("*.npz"))  # two EvoGym recordings per task
TRIPED_SINE = DATA / "walker_triped_sine.npz"  # EvoGym goes unstable at step 264 (-3, terminated)
HORIZON_CAP = 100  # steps compared per task reference, to keep the 36 of them to seconds
# References compared over their whole short horizon, which is their whole episode: the endings
# by TimeLimit truncation (400 steps), by reaching the goal (345) and by falling off (290).
WHOLE_EPISODES = {"climber_v0_biped_sine", "downstepper_v0_biped_sine", "platformjumper_v0_biped_sine"}
STARTS = (0, 3, 7)  # vector steps at which the copies start the recorded episode


def drive(env, actions):
    """obs (T+1, n), rewards, terminated, truncated of one episode driven by `actions`."""
    obs, _ = env.reset(seed=0)
    out = [obs], [], [], []
    for a in actions:
        o, r, te, tr, _ = env.step(a)
        for seq, x in zip(out, (o, r, te, tr)):
            seq.append(x)
        if te or tr:
            break
    return [np.array(x) for x in out]


@pytest.mark.filterwarnings("ignore:.*symmetric and normalized space")  # EvoGym's [0.6, 1.6] box
def test_gymnasium_and_sb3_checkers_pass_on_the_single_env():
    from gymnasium.utils.env_checker import check_env

    check_env(gym.make("voxtai/Walker-v0", body="biped").unwrapped, skip_render_check=True)
    sb3_checker = pytest.importorskip("stable_baselines3.common.env_checker")
    sb3_checker.check_env(ve.VoxtaiEnv("worm"), warn=False)


@pytest.mark.filterwarnings("ignore:.*symmetric and normalized space", "ignore:.*is out of date")
@pytest.mark.parametrize("task", ["UpStepper-v0", "Climber-v0", "Balancer-v0"])
def test_gymnasium_checker_passes_on_other_tasks(task):
    from gymnasium.utils.env_checker import check_env

    env = gym.make(f"voxtai/{task}", body="biped")
    assert env.spec.max_episode_steps == {"UpStepper-v0": 600, "Climber-v0": 400, "Balancer-v0": 600}[task]
    check_env(env.unwrapped, skip_render_check=True)


@pytest.mark.usefixtures("world_kernels")  # the worlds' kernels: conftest.py
@pytest.mark.filterwarnings("ignore:.*symmetric and normalized space", "ignore:.*is out of date")
def test_gymnasium_checker_passes_on_every_task_with_other_bodies_or_draws():
    from gymnasium.utils.env_checker import check_env

    from voxtai.sim.worlds import load_world

    tasks = [t for t in TASKS if load_world(t).bodies or t == "BidirectionalWalker-v0"]
    assert len(tasks) == 14
    for task in tasks:
        env = gym.make(f"voxtai/{task}", body="biped")
        assert env.spec.max_episode_steps == load_world(task).max_episode_steps
        check_env(env.unwrapped, skip_render_check=True)
        first, _ = env.reset(seed=5)
        again, _ = env.reset(seed=5)
        assert np.array_equal(first, again), task


@pytest.mark.parametrize("path", TASK_CASES, ids=lambda p: p.stem)
def test_single_env_reproduces_evogym_observations_and_rewards(path):
    assert len(TASK_CASES) == 2
    case = load_case(path)
    ref = case.reference
    env = gym.make("voxtai/Walker-v0", body=case.body)
    assert env.observation_space.shape == ref["obs"].shape[1:]  # 2 + 2 n_points, EvoGym's
    assert env.action_space.shape == case.actions.shape[1:]
    obs, rewards, terminated, truncated = drive(env, case.actions)
    h = short_horizon(ref)
    assert h >= 40
    assert np.abs(obs[: h + 1] - ref["obs"][: h + 1]).max() <= 1e-6
    np.testing.assert_allclose(rewards[:h], ref["reward"][:h], rtol=0, atol=1e-12)
    # Both episodes run to EvoGym's time limit: truncated at step 500, never terminated.
    assert len(rewards) == len(ref["reward"]) == 500
    assert np.array_equal(terminated, ref["terminated"]) and np.array_equal(truncated, ref["truncated"])
    assert env.observation_space.contains(obs[-1])


def test_single_env_instability_ends_like_evogym_and_needs_reset():
    case = load_case(TRIPED_SINE)
    env = ve.VoxtaiEnv(case.body)
    obs, rewards, terminated, truncated = drive(env, case.actions)
    assert len(rewards) == len(case.reference["reward"]) == 264
    assert terminated[-1] and not terminated[:-1].any() and not truncated.any()
    assert rewards[-1] == -3.0 and np.array_equal(obs[-1], obs[-2])
    with pytest.raises(ve.ResetNeeded, match="call reset"):
        env.step(case.actions[0])
    assert np.array_equal(env.reset()[0], obs[0])


def drive_staggered(vec, actions, starts, steps):
    """obs (steps+1, n, d), rewards, terminated, truncated (steps, n) of a NEXT_STEP vector env
    whose copy k is restarted by reset_mask at step starts[k]; every copy plays `actions` from its
    own start (before it, from step 0, so the restarted copies have moved, flipped, ...)."""
    obs, _ = vec.reset(seed=0)
    out = [obs], [], [], []
    for t in range(steps):
        mask = np.array([s == t for s in starts])
        if t > 0 and mask.any():
            out[0][-1], _ = vec.reset(options={"reset_mask": mask})
        a = np.stack([actions[min(t - s if t >= s else t, len(actions) - 1)] for s in starts])
        for seq, x in zip(out, vec.step(a)[:4]):
            seq.append(x)
    return [np.array(x) for x in out]


@pytest.mark.filterwarnings("ignore:.*is out of date")  # gymnasium on EvoGym's -v0 ids with a -v1/-v2
@pytest.mark.parametrize("path", ALL_TASK_CASES, ids=lambda p: p.stem)
def test_single_and_vector_env_follow_evogym_on_every_task(path):
    """The recorded actions through gym.make and through make_vec with staggered per-copy resets:
    EvoGym's observation size, every obs entry within 1e-6 and rewards within 1e-9 of EvoGym's
    before half the chaos onset, the same flags at every step (so the same ending where the
    episode ends within the compared steps), and copies equal to the single env bit for bit."""
    case = load_case(path)
    ref = case.reference
    env = gym.make(f"voxtai/{case.task}", body=case.body)
    assert env.observation_space.shape == ref["obs"].shape[1:]
    assert env.action_space == gym.spaces.Box(0.6, 1.6, case.actions.shape[1:], np.float64)
    h = short_horizon(ref)
    if path.stem not in WHOLE_EPISODES:
        h = min(h, HORIZON_CAP)
    obs, rewards, terminated, truncated = drive(env, case.actions[:h])
    assert len(rewards) == h  # short_horizon never passes EvoGym's episode end
    assert np.abs(obs - ref["obs"][: h + 1]).max() <= 1e-6
    np.testing.assert_allclose(rewards, ref["reward"][:h], rtol=0, atol=1e-9)
    assert np.array_equal(terminated, ref["terminated"][:h]) and np.array_equal(truncated, ref["truncated"][:h])

    vec = ve.make_vec(case.task, case.body, len(STARTS))
    v_obs, v_rew, v_term, v_trunc = drive_staggered(vec, case.actions, STARTS, max(STARTS) + h + 1)
    for k, s in enumerate(STARTS):
        assert np.array_equal(v_obs[s: s + h + 1, k], obs), k
        assert np.array_equal(v_rew[s: s + h, k], rewards) and np.array_equal(v_term[s: s + h, k], terminated)
        assert np.array_equal(v_trunc[s: s + h, k], truncated)
    if terminated[-1] or truncated[-1]:  # the next step restarts the copy (NEXT_STEP)
        s = STARTS[0] + h
        assert np.array_equal(v_obs[s + 1, 0], obs[0]) and v_rew[s, 0] == 0 and not v_term[s, 0] | v_trunc[s, 0]


def _schedule(case, n, t):
    """Copy k plays the case's actions from offset 7 k, so copies differ and end at different steps."""
    return np.stack([case.actions[(t + 7 * k) % len(case.actions)] for k in range(n)])


@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP])
@pytest.mark.parametrize("task, path", [("Walker-v0", TRIPED_SINE),
                                        ("Flipper-v0", DATA / "tasks" / "flipper_v0_biped_sine.npz")])
def test_vector_env_equals_gymnasium_sync_vector_env(mode, task, path):
    """Flipper-v0 counts turns in task memory, which a restart must clear per copy."""
    case = load_case(path)
    n, limit, steps = 3, 11, 30  # several truncations and autoresets per copy
    sync = gym.vector.SyncVectorEnv(
        [lambda: gym.make(f"voxtai/{task}", body=case.body, max_episode_steps=limit)] * n, autoreset_mode=mode)
    ours = ve.make_vec(task, case.body, n, max_episode_steps=limit, autoreset_mode=mode)
    assert ours.metadata["autoreset_mode"] == mode
    assert np.array_equal(sync.reset(seed=0)[0], ours.reset(seed=0)[0])
    ended = 0
    for t in range(steps):
        a = _schedule(case, n, t)
        expected, got = sync.step(a), ours.step(a)
        for x, y in zip(expected[:4], got[:4]):
            assert x.dtype == y.dtype and np.array_equal(x, y), t
        assert expected[4].keys() == got[4].keys()
        if mode == AutoresetMode.SAME_STEP and got[4]:
            assert np.array_equal(expected[4]["_final_obs"], got[4]["_final_obs"])
            for i in np.flatnonzero(got[4]["_final_obs"]):
                assert np.array_equal(expected[4]["final_obs"][i], got[4]["final_obs"][i])
        ended += int((got[2] | got[3]).sum())
    assert ended == n * (steps // limit)


def test_vector_env_termination_and_autoreset_equal_sync_vector_env():
    case = load_case(TRIPED_SINE)
    sync = gym.vector.SyncVectorEnv([lambda: gym.make("voxtai/Walker-v0", body=case.body)] * 2)
    ours = ve.make_vec("Walker-v0", case.body, 2)
    sync.reset(seed=0)
    ours.reset(seed=0)
    for t in range(265):  # copy 0 goes unstable at step 264; the next step restarts it
        a = np.stack([case.actions[t % 264], case.actions[(t + 100) % 264]])
        expected, got = sync.step(a), ours.step(a)
        for x, y in zip(expected[:4], got[:4]):
            assert np.array_equal(x, y), t
        if t == 263:
            assert got[2][0] and got[1][0] == -3.0
    assert got[1][0] == 0.0 and not got[2][0]  # the NEXT_STEP reset step


def test_vector_env_spaces_arrays_and_gym_make_vec():
    vec = gym.make_vec("voxtai/Walker-v0", num_envs=4, body="biped")
    assert isinstance(vec, ve.VoxtaiVectorEnv) and vec.max_episode_steps == 500
    assert vec.observation_space == batch_space(vec.single_observation_space, 4)
    assert vec.action_space == batch_space(vec.single_action_space, 4)
    obs, _ = vec.reset(seed=1)
    assert obs.shape == (4, vec.single_observation_space.shape[0]) and obs.dtype == np.float64
    obs2, reward, terminated, truncated, _ = vec.step(vec.action_space.sample())
    assert vec.observation_space.contains(obs2) and not np.shares_memory(obs, obs2)
    assert reward.shape == (4,) and terminated.dtype == np.bool_ and truncated.dtype == np.bool_
    tv = ve.make_vec("Walker-v0", "biped", 4, as_torch=True)
    t_obs, _ = tv.reset()
    t_step = tv.step(torch.as_tensor(vec.action_space.sample()))
    assert torch.is_tensor(t_obs) and np.array_equal(t_obs.numpy(), obs)
    assert all(torch.is_tensor(x) for x in t_step[:4])
    stats = gym.wrappers.vector.RecordEpisodeStatistics(ve.make_vec("Walker-v0", "worm", 2, max_episode_steps=3))
    stats.reset(seed=0)
    infos = [stats.step(np.ones((2, 10)))[4] for _ in range(3)]
    assert infos[-1]["episode"]["l"].tolist() == [3, 3]


def test_vector_step_is_one_simulator_call_for_all_copies(monkeypatch):
    vec = ve.make_vec("Walker-v0", "biped", 64, max_episode_steps=2)
    calls = []
    step = type(vec._batch.sim).step
    monkeypatch.setattr(type(vec._batch.sim), "step", lambda self, *a: calls.append(self.batch_size) or step(self, *a))
    vec.reset()
    for _ in range(3):  # includes the autoreset step
        vec.step(np.ones((64, vec.single_action_space.shape[0])))
    assert calls == [64, 64, 64]


def test_disabled_autoreset_resets_only_the_masked_copies():
    vec = ve.make_vec("Walker-v0", "biped", 3, max_episode_steps=2, autoreset_mode="Disabled")
    first, _ = vec.reset()
    a = np.full((3, 18), 1.5)
    vec.step(a)
    moved = vec.step(a)[0]
    with pytest.raises(ve.ResetNeeded, match="reset_mask"):
        vec.step(a)
    obs, _ = vec.reset(options={"reset_mask": np.array([False, True, False])})
    assert np.array_equal(obs[1], first[1]) and np.array_equal(obs[[0, 2]], moved[[0, 2]])
    with pytest.raises(gym.error.Error, match="reset_mask"):
        vec.reset(options={"reset_mask": np.array([1, 0, 1])})


@pytest.mark.parametrize("body, message", [
    ([[3, 0, 3], [0, 0, 0], [3, 3, 3]], "disconnected"),
    ([[1, 1], [2, 2]], "no actuator"),
    ([[3, 7], [3, 3]], "outside 0..4"),
    (None, "no body given"),
    ("snake", "not a body name"),
])
def test_bad_bodies_get_one_clear_gymnasium_error(body, message):
    for make in (lambda: gym.make("voxtai/Walker-v0", body=body), lambda: ve.make_vec("Walker-v0", body, 2)):
        with pytest.raises(ve.InvalidBody, match=message) as info:
            make()
        assert isinstance(info.value, gym.error.Error)


@pytest.mark.parametrize("count", [0, -1, True, 2.5, 10**9])
def test_bad_batch_sizes_get_one_clear_gymnasium_error_before_anything_is_allocated(count):
    """10**9 copies used to build a name per copy first, and the process was killed for memory."""
    with pytest.raises(gym.error.Error, match="num_envs"):
        ve.make_vec("Walker-v0", "worm", count)
    with pytest.raises(gym.error.Error, match="count must be an integer from 1 to 131,072"):
        ve.initial_genomes("modular", count)


@pytest.mark.filterwarnings("ignore:.*is out of date")
def test_bad_actions_get_one_clear_gymnasium_error():
    env = gym.make("voxtai/Walker-v0", body="worm")
    env.reset()
    vec = ve.make_vec("Walker-v0", "worm", 3)
    vec.reset()
    nan = np.ones((3, 10))
    nan[2, 4] = np.nan
    for call, action, message in [
        (env.step, np.ones(9), r"shape \(9,\), expected \(10,\)"),
        (env.step, np.ones((1, 10)), "shape"),
        (env.step, np.r_[np.ones(9), np.nan], "NaN in the actions"),
        (env.step, ["a"] * 10, "array of numbers"),
        (vec.step, np.ones(10), r"expected \(3, 10\)"),
        (vec.step, nan, r"NaN in the actions of env\(s\) \[2\]"),
    ]:
        with pytest.raises(ve.InvalidAction, match=message) as info:
            call(action)
        assert isinstance(info.value, gym.error.InvalidAction)
    with pytest.raises(gym.error.UnregisteredEnv, match="no task 'Swimmer-v9'; known: Walker-v0, UpStepper-v0"):
        ve.make_vec("Swimmer-v9", "worm", 1)
    with pytest.raises(gym.error.UnregisteredEnv, match="HeightMaximizer-v0"):
        ve.VoxtaiEnv("worm", task="Swimmer-v9")
    with pytest.raises(ve.InvalidBody, match="does not fit Climber-v0's start area"):
        gym.make("voxtai/Climber-v0", body=np.full((1, 7), 3))


def test_es_evaluate_scores_a_population_in_one_batch():
    genomes = ve.initial_genomes("modular", 3, seed=4)
    assert genomes.shape == (3, ve.genome_size("modular"))
    together = ve.evaluate(genomes, "biped", "modular", "Walker-v0", steps=40)
    alone = np.array([ve.evaluate(g[None], "biped", "modular", steps=40)[0] for g in genomes])
    assert np.array_equal(together, alone) and len(set(together.tolist())) == 3
    worm = ve.evaluate(genomes, "worm", "modular", steps=40)
    joint = ve.evaluate(torch.as_tensor(genomes), ["biped", "worm"], "modular", steps=40)
    assert np.array_equal(joint, np.minimum(together, worm))
    with pytest.raises(ve.InvalidBody):
        ve.evaluate(genomes, [[3, 0, 3]], "modular", steps=4)


def test_es_evaluate_on_a_task_is_the_pipelines_task_episode():
    """UpStepper-v0: the controllers see the floor ahead (11 more inputs), episodes are the task's
    600 steps scored by the summed reward, as the pipeline's episodes.evaluate on that task."""
    from voxtai.evolve.episodes import EpisodeConfig, Individual, evaluate
    from voxtai.sim.body import named_body

    assert ve.genome_size("modular", "UpStepper-v0") > ve.genome_size("modular")
    genomes = ve.initial_genomes("modular", 2, seed=1, task="UpStepper-v0")
    assert genomes.shape == (2, ve.genome_size("modular", "UpStepper-v0"))
    f = ve.evaluate(genomes, "biped", "modular", "UpStepper-v0")
    pipeline = evaluate([Individual([named_body("biped")], torch.as_tensor(g)) for g in genomes],
                        EpisodeConfig(controller="modular", task="UpStepper-v0"))
    assert np.array_equal(f, pipeline.fitness) and f[0] != f[1]
    assert (pipeline.steps > 0).all() and (pipeline.steps <= 600).all()
    with pytest.raises(gym.error.Error, match="apply to Walker-v0 only; UpStepper-v0 runs its own 600-step"):
        ve.evaluate(genomes, "biped", "modular", "UpStepper-v0", steps=40)
    with pytest.raises(ve.InvalidBody, match="start area"):
        ve.evaluate(genomes[:, :ve.genome_size("modular", "Climber-v0")], np.full((1, 7), 3), "modular", "Climber-v0")


def test_cma_and_evotorch_ask_tell_drive_the_batched_evaluation():
    cma = pytest.importorskip("cma")
    x0 = ve.initial_genomes("global", 1, seed=0)[0]
    es = cma.CMAEvolutionStrategy(x0, 0.05, {"popsize": 4, "CMA_diagonal": True, "seed": 3, "verbose": -9})
    seen = []
    for _ in range(2):
        xs = es.ask()
        f = ve.evaluate(np.array(xs), "biped", "global", steps=24)
        es.tell(xs, (-f).tolist())
        seen.extend(f)
    assert es.result.fbest == -max(seen) and es.countevals == 8
    functional = pytest.importorskip("evotorch.algorithms.functional")
    state = functional.pgpe(center_init=torch.as_tensor(x0), center_learning_rate=0.01, stdev_learning_rate=0.1,
                            objective_sense="max", stdev_init=0.05)
    population = functional.pgpe_ask(state, popsize=4)
    f = torch.as_tensor(ve.evaluate(population, "biped", "global", steps=24))
    new = functional.pgpe_tell(state, population, f)
    assert not torch.equal(new.optimizer_state.center, state.optimizer_state.center)


def test_sb3_ppo_trains_on_the_vector_env():
    pytest.importorskip("stable_baselines3")
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecMonitor

    from voxtai.envs.sb3 import SB3VecEnv

    with pytest.raises(gym.error.Error, match="SameStep"):
        SB3VecEnv(ve.make_vec("Walker-v0", "biped", 2))
    vec = VecMonitor(SB3VecEnv(ve.make_vec("Walker-v0", "biped", 8, max_episode_steps=50, autoreset_mode="SameStep")))
    model = PPO("MlpPolicy", vec, n_steps=128, batch_size=256, n_epochs=2, seed=0, device="cpu")
    model.learn(2048)
    episodes = list(model.ep_info_buffer)
    assert model.num_timesteps == 2048 and len(episodes) == 8 * (2048 // 8 // 50)
    assert all(e["l"] == 50 for e in episodes) and all(np.isfinite(e["r"]) for e in episodes)
