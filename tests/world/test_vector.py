"""The Gymnasium vector env (``warehouse.vector_env``): equal to Gymnasium's own
``SyncVectorEnv`` over the single env in each of Gymnasium's autoreset modes (observations,
rewards, flags and infos with their ``_key`` masks), masked resets, fleets, and TorchRL's
``GymWrapper`` over it."""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import warehouse

SPEC = "generated:5-7x5-7:p1-3:w0.2"
MODES = (AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP, AutoresetMode.DISABLED)


def _same_infos(ours: dict, theirs: dict, where: str) -> None:
    """Both info dicts hold the same keys, masks and values (nested ``final_info`` too)."""
    assert set(ours) == set(theirs), f"{where}: keys {sorted(ours)} vs {sorted(theirs)}"
    for key, value in theirs.items():
        if isinstance(value, dict):
            _same_infos(ours[key], value, f"{where}/{key}")
        elif value.dtype == object:
            for a, b in zip(ours[key], value):
                assert (a is None and b is None) or np.array_equal(a, b), f"{where}: {key}"
        else:
            assert ours[key].dtype == value.dtype, f"{where}: {key} dtype"
            assert np.array_equal(ours[key], value), f"{where}: {key}"


def _pair(n, mode, **kwargs):
    vec = warehouse.vector_env(n, max_steps=30, autoreset_mode=mode, **kwargs)
    sync = gymnasium.vector.SyncVectorEnv(
        [lambda: warehouse.PieceCollectEnv(max_steps=30, **kwargs) for _ in range(n)],
        autoreset_mode=mode,
    )
    return vec, sync


@pytest.mark.parametrize("mode", MODES, ids=lambda m: m.name)
@pytest.mark.parametrize(
    "kwargs",
    [
        dict(map="complex_4"),
        dict(layouts=SPEC),  # a new level every episode, as the README writes it
        dict(layouts=SPEC, observation="agnostic", observation_max=(7, 7, 3), layout_info=True),
        dict(layouts=SPEC + ":n64"),
        dict(layouts=SPEC + ":n64", observation="agnostic", observation_max=(7, 7, 3)),
        dict(layouts=SPEC, observation="agnostic", observation_max=(7, 7, 3), trail=3),
        dict(layouts=SPEC + ":n64", collect="action", piece_motion=0.3, layout_info=True),
        dict(layouts=["simple_1", "complex_4"], split="test"),
    ],
)
@pytest.mark.slow
def test_the_vector_env_equals_sync_vector_env(kwargs, mode):
    n = 6
    vec, sync = _pair(n, mode, **kwargs)
    assert vec.metadata["autoreset_mode"] == mode == vec.autoreset_mode
    obs_v, info_v = vec.reset(seed=7)
    obs_s, info_s = sync.reset(seed=7)
    assert np.array_equal(obs_v, obs_s)
    _same_infos(info_v, info_s, "reset")
    rng = np.random.default_rng(1)
    ends = 0
    for t in range(150):
        actions = rng.integers(0, vec.single_action_space.n, n)
        out_v, out_s = vec.step(actions), sync.step(actions)
        for a, b in zip(out_v[:4], out_s[:4]):
            assert np.array_equal(a, b), f"step {t}"
        _same_infos(out_v[4], out_s[4], f"step {t}")
        done = out_v[2] | out_v[3]
        ends += int(done.sum())
        if mode == AutoresetMode.DISABLED and done.any():  # the caller resets what ended
            seeds = [int(s) for s in rng.integers(0, 1000, n)]
            obs_v, info_v = vec.reset(seed=seeds, options={"reset_mask": done})
            obs_s, info_s = sync.reset(seed=seeds, options={"reset_mask": done.copy()})
            assert np.array_equal(obs_v, obs_s)
            _same_infos(info_v, info_s, f"reset {t}")
    assert ends > n  # episodes ended and restarted
    if "layouts" in kwargs and "collect" not in kwargs:
        assert vec.optimum(0) == warehouse.solve(vec.layout(0)).total_return


def test_a_masked_reset_leaves_the_other_worlds_alone():
    vec = warehouse.vector_env(4, layouts=SPEC, max_steps=40)
    vec.reset(seed=0)
    for _ in range(3):
        obs, *_ = vec.step(np.array([0, 1, 2, 3]))
    mask = np.array([False, True, False, False])
    again, info = vec.reset(options={"reset_mask": mask})
    assert np.array_equal(again[~mask], obs[~mask])  # untouched worlds keep their view
    assert info["steps"].tolist() == [0, 0, 0, 0] and info["_steps"].tolist() == mask.tolist()
    assert vec._stepper.state.steps.tolist() == [3, 0, 3, 3]
    with pytest.raises(ValueError, match="reset_mask"):
        vec.reset(options={"reset_mask": [True] * 4})
    with pytest.raises(ValueError, match="at least one True"):
        vec.reset(options={"reset_mask": np.zeros(4, dtype=bool)})


def test_disabled_autoreset_refuses_to_step_an_ended_world():
    vec = warehouse.vector_env(2, map="simple_1", max_steps=2, autoreset_mode="disabled")
    vec.reset(seed=0)
    vec.step(np.zeros(2, dtype=np.int64))
    *_, trunc, _ = vec.step(np.zeros(2, dtype=np.int64))
    assert trunc.all()
    with pytest.raises(RuntimeError, match="reset them first"):
        vec.step(np.zeros(2, dtype=np.int64))
    with pytest.raises(ValueError, match="autoreset_mode must be one of"):
        warehouse.vector_env(2, autoreset_mode="sometimes")


def test_the_vector_env_holds_fleets():
    vec = warehouse.vector_env(4, map="fleet_3", max_steps=20)
    obs, _ = vec.reset(seed=0)
    assert obs.shape == (4, 3, 42) and vec.action_space.shape == (4, 3)
    obs, reward, term, trunc, info = vec.step(np.zeros((4, 3), dtype=np.int64))
    assert reward.shape == (4, 3) and term.shape == (4,) and info["carrying"].shape == (4, 3)
    assert info["position"].shape == (4, 3, 2) and info["_carrying"].all()


@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP])
def test_a_fleet_world_that_restarts_shows_its_new_episode(mode):
    """After a fleet world's episode ends, the observation that starts the next episode is
    the rules' observation of the fresh world, not the view its robots kept at the goal."""
    vec = warehouse.vector_env(2, map="fleet_corridor", max_steps=3, autoreset_mode=mode)
    start, _ = vec.reset(seed=0)
    rng = np.random.default_rng(0)
    for _ in range(3):
        obs, _, term, trunc, info = vec.step(rng.integers(0, 4, (2, 2)))
    assert trunc.all()
    if mode == AutoresetMode.NEXT_STEP:
        obs, *_ = vec.step(rng.integers(0, 4, (2, 2)))
    else:
        assert info["_final_obs"].all() and info["final_info"]["steps"].tolist() == [3, 3]
    assert np.array_equal(obs, start)


def test_the_world_description_builds_the_vector_env():
    world = warehouse.World.of(layouts=SPEC, observation="agnostic", max_steps=25)
    vec = warehouse.vector_env(3, world=world)
    assert vec.world.source.levels is None and vec.max_steps == 25  # every level, as the env
    assert warehouse.vector_env(3, world=world, pool=64).world.source.levels == 64
    assert vec.single_observation_space.shape == (world.observation_size,)
    with pytest.raises(ValueError, match="not both"):
        warehouse.vector_env(3, world=world, vision=5)


def test_torchrls_gym_wrapper_takes_the_vector_env():
    """TorchRL reads ``autoreset_mode`` and takes SAME_STEP: its specs check and a collector
    gathers frames across episode ends."""
    pytest.importorskip("torchrl")
    from torchrl.collectors import Collector
    from torchrl.envs import GymWrapper
    from torchrl.envs.utils import check_env_specs

    vec = warehouse.vector_env(4, layouts=SPEC, max_steps=15, autoreset_mode="same_step")
    env = GymWrapper(vec)
    check_env_specs(env)
    collector = Collector(env, None, frames_per_batch=80, total_frames=160)
    frames = 0
    for batch in collector:
        frames += batch.numel()
        assert batch["next", "done"].any()  # 20 steps of episodes of at most 15
    collector.shutdown()
    assert frames == 160


def test_a_fleet_world_on_every_level_plays_as_the_pettingzoo_env():
    """A two-robot source of unbounded levels: world i of the vector env (each level in its
    own slot) gives, episode after episode, what the PettingZoo env seeded ``seed + i``
    gives for the same actions (its next episode drawn by a plain ``reset()``)."""
    spec = "generated:5-6x5-6:p1-2:r2:w0.1"
    n = 3
    vec = warehouse.vector_env(n, layouts=spec, max_steps=12, layout_info=True)
    envs = [warehouse.parallel_env(layouts=spec, max_steps=12) for _ in range(n)]
    obs, info = vec.reset(seed=5)
    restart = np.zeros(n, dtype=bool)
    for i, env in enumerate(envs):
        first, _ = env.reset(seed=5 + i)
        assert np.array_equal(obs[i], np.stack([first[a] for a in env.possible_agents]))
    rng = np.random.default_rng(2)
    episodes = 0
    for t in range(80):
        actions = rng.integers(0, 4, (n, 2))
        obs, reward, term, trunc, info = vec.step(actions)
        for i, env in enumerate(envs):
            if restart[i]:  # NEXT_STEP: this step only reset world i
                new, _ = env.reset()
                assert np.array_equal(obs[i], np.stack([new[a] for a in env.possible_agents]))
                assert info["layout"][i] == env.layout.name and reward[i].sum() == 0
                continue
            moves = {a: int(actions[i, k]) for k, a in enumerate(env.possible_agents)
                     if a in env.agents}  # fmt: skip
            seen, rewards, *_ = env.step(moves)
            for k, a in enumerate(env.possible_agents):
                if a in seen:
                    assert np.array_equal(obs[i, k], seen[a]), (t, i, a)
                assert reward[i, k] == rewards.get(a, 0.0), (t, i, a)
            assert bool(term[i] or trunc[i]) == (not env.agents), (t, i)
        restart = term | trunc
        episodes += int(restart.sum())
    assert episodes > 2 * n
