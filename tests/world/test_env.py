"""The PettingZoo env and the Gymnasium view, checked by the libraries' own test utilities."""

from __future__ import annotations

import random
import sys

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from pettingzoo.test import api_test, parallel_api_test, render_test
from pettingzoo.utils.conversions import parallel_to_aec

import warehouse
from tests.helpers import same
from warehouse import DOWN, LEFT, RIGHT, UP

#: One robot, 12 pieces: 88 free cells x 2^12 states, beyond the one-robot tables.
BIG = warehouse.parse_map(
    "\n".join(["S" + "." * 9, *["P" * 6 + "." * 4] * 2, *["." * 10] * 6, "." * 9 + "G"])
)


@pytest.mark.parametrize("n_robots", [1, 2, 4])
def test_pettingzoo_api(map_name, n_robots):
    parallel_api_test(warehouse.parallel_env(map=map_name, n_robots=n_robots), num_cycles=300)
    api_test(
        parallel_to_aec(warehouse.parallel_env(map=map_name, n_robots=n_robots)), num_cycles=300
    )


def test_aec_constructor():
    aec = warehouse.env(map="fleet_3")
    api_test(aec, num_cycles=200)
    assert aec.possible_agents == ["robot_0", "robot_1", "robot_2"]


@pytest.mark.parametrize("name", ["simple_3", "fleet_3"])
def test_render_test(name):
    render_test(lambda render_mode=None: warehouse.env(map=name, render_mode=render_mode))


def test_spaces_and_names():
    env = warehouse.parallel_env(map="fleet_3")
    assert env.possible_agents == ["robot_0", "robot_1", "robot_2"]
    space = env.observation_space("robot_1")
    assert space is env.observation_space("robot_1")
    assert space.shape == (4 * 9 + 4 + 2,) and space.dtype == np.float32
    assert (space.low.min(), space.high.max()) == (0.0, 1.0)
    assert env.action_space("robot_0") is env.action_space("robot_0")
    assert env.action_space("robot_0").n == 4
    assert (UP, DOWN, LEFT, RIGHT) == (0, 1, 2, 3)
    assert warehouse.parallel_env().observation_space("robot_0").shape == (32,)


def test_terminated_truncated_and_agents_emptied():
    env = warehouse.parallel_env(map="simple_1", max_steps=3)
    env.reset()
    for t in range(1, 4):
        _, rewards, terms, truncs, infos = env.step({"robot_0": UP})
        assert rewards["robot_0"] == -11.0 and infos["robot_0"]["blocked"] == 1
        assert (terms["robot_0"], truncs["robot_0"]) == (False, t == 3)
    assert env.agents == []
    with pytest.raises(RuntimeError, match="call reset"):
        env.step({"robot_0": UP})
    env = warehouse.parallel_env(map="simple_1")
    env.reset()
    plan = warehouse.solve("simple_1")
    for action in plan.actions:
        _, rewards, terms, truncs, _ = env.step({"robot_0": action})
    assert terms == {"robot_0": True} and truncs == {"robot_0": False} and env.agents == []
    assert env.episode_returns["robot_0"] == 188.0


def test_infos_have_the_same_numeric_keys_from_reset():
    env = warehouse.parallel_env(map="fleet_3")
    _, infos = env.reset(seed=1)
    keys = {"position", "carrying", "blocked", "bumped", "steps"}
    assert all(set(info) == keys for info in infos.values())
    assert infos["robot_1"]["position"].tolist() == [0, 8]
    rng = np.random.default_rng(0)
    while env.agents:
        _, _, _, _, infos = env.step({a: int(rng.integers(4)) for a in env.agents})
        for info in infos.values():
            assert set(info) == keys
            assert info["position"].dtype == np.int64 and info["position"].shape == (2,)
            assert all(isinstance(info[k], int) for k in ("carrying", "blocked", "bumped", "steps"))


@pytest.mark.parametrize(
    "actions, pattern",
    [
        ({"robot_0": 4}, r"invalid action 4 for robot_0"),
        ({"robot_0": -1}, r"invalid action -1 for robot_0"),
        ({"robot_0": "up"}, r"invalid action 'up' for robot_0"),
        ({"robot_0": 1.5}, r"invalid action 1.5 for robot_0"),
        ({"robot_0": True}, r"invalid action True for robot_0"),
        ({"robot_0": np.array([1, 2])}, r"invalid action .* for robot_0"),
        ({"robot_0": 1, "robot_9": 1}, r"unknown robot 'robot_9'"),
        ({"robot_9": 1}, r"unknown robot 'robot_9'"),  # one key, not the robot's
        ({}, r"no action for robot_0"),
        ([1], r"actions must be a dict"),
    ],
)
@pytest.mark.parametrize("backend", ["table", "rules"])
def test_bad_actions_raise_value_error(actions, pattern, backend):
    env = warehouse.parallel_env(map="simple_3", backend=backend)
    env.reset()
    with pytest.raises(ValueError, match=pattern):
        env.step(actions)


def test_numpy_and_torch_style_actions_are_accepted():
    env = warehouse.parallel_env(map="simple_3")
    env.reset()
    for action in (np.int64(1), np.array(1), np.int32(3)):
        _, rewards, _, _, _ = env.step({"robot_0": action})
        assert rewards["robot_0"] in (-1.0, -11.0, 99.0)


@pytest.mark.parametrize("backend", ["table", "rules"])
def test_action_members_step_exactly_like_their_ints(backend):
    """``Action`` members (an IntEnum, so not exactly ``int``) take the validating path of the
    table backend's fast check and must give the same episode as plain ints."""
    plan = warehouse.solve("simple_3").actions
    logs = []
    for as_action in (int, warehouse.Action):
        env = warehouse.parallel_env(map="simple_3", backend=backend)
        log = [env.reset()]
        log += [env.step({"robot_0": as_action(a)}) for a in plan]
        logs.append(log)
        assert env.episode_returns == {"robot_0": 584.0}
    assert same(logs[0], logs[1])
    assert warehouse.Action(3) is warehouse.RIGHT and [*warehouse.Action] == [0, 1, 2, 3, 4]


def test_actions_of_finished_robots_are_ignored():
    env2 = warehouse.parallel_env(map=warehouse.parse_map("SSG\n...\n"))
    env2.reset()
    env2.step({"robot_0": DOWN, "robot_1": RIGHT})  # robot_1 reaches the goal
    assert env2.agents == ["robot_0"]
    obs, rewards, _, _, _ = env2.step({"robot_0": RIGHT, "robot_1": 99})
    assert list(rewards) == ["robot_0"] and list(obs) == ["robot_0"]


def _rollout(env, seed, steps):
    """Seeded random actions across resets; returns everything the env said."""
    rng = np.random.default_rng(seed)
    log = []
    obs, infos = env.reset(seed=seed)
    log.append((obs, infos))
    for _ in range(steps):
        if not env.agents:
            log.append(env.reset())
            continue
        log.append(env.step({a: int(rng.integers(4)) for a in env.agents}))
    return log


@pytest.mark.parametrize("name, n", [("simple_3", 1), ("complex_4", 1), ("fleet_3", 3)])
def test_determinism_across_resets_and_global_seeds(name, n):
    def seed_globals(seed: int) -> None:
        random.seed(seed)
        np.random.seed(seed)
        torch = sys.modules.get("torch")  # seeded too when some test imported it; the world
        if torch is not None:  # itself never imports torch (test_package.py)
            torch.manual_seed(seed)

    for seed in (0, 1, 7):
        seed_globals(seed)
        first = _rollout(warehouse.parallel_env(map=name, n_robots=n, max_steps=60), seed, 1200)
        seed_globals(seed + 100)
        second = _rollout(warehouse.parallel_env(map=name, n_robots=n, max_steps=60), seed, 1200)
        assert len(first) == 1201 and same(first, second)
        assert sum(1 for entry in first if len(entry) == 2) > 5, "several resets happened"


def test_reset_seed_makes_action_sampling_reproducible():
    env = warehouse.parallel_env(map="fleet_3")
    env.reset(seed=3)
    a = [env.action_space(r).sample() for r in env.agents]
    env.reset(seed=3)
    assert a == [env.action_space(r).sample() for r in env.agents]


def test_gymnasium_view():
    env = gymnasium.make("warehouse/PieceCollect-v0", map="complex_4", vision=5, max_steps=40)
    check_env(env.unwrapped)
    obs, info = env.reset(seed=0)
    assert obs.shape == (3 * 25 + 4 + 2,) and set(info) >= {"position", "carrying", "blocked"}
    steps = 0
    while True:
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        steps += 1
        if terminated or truncated:
            break
    assert steps <= 40 and (terminated or steps == 40)
    with pytest.raises(ValueError, match="one robot"):
        gymnasium.make("warehouse/PieceCollect-v0", map="fleet_3", n_robots=2)


@pytest.mark.parametrize(
    "kwargs, pattern",
    [
        ({"max_steps": 0}, "max_steps must be a positive integer"),
        ({"vision": 2}, "vision must be 0 or a positive odd integer"),
        ({"render_mode": "video"}, "render_mode must be one of"),
        ({"rewards": {"bonus": 1}}, "bad rewards"),
        ({"rewards": {"piece": float("nan")}}, "reward piece must be finite"),
        ({"backend": "gpu"}, "backend must be"),
        ({"map": BIG, "backend": "table"}, "backend 'table' needs at most 65536 states"),
        ({"n_robots": 0}, "n_robots must be a positive integer"),
        ({"map": "nowhere"}, "no such map"),
    ],
)
def test_bad_constructor_arguments(kwargs, pattern):
    with pytest.raises(ValueError, match=pattern):
        warehouse.parallel_env(**kwargs)


@pytest.mark.parametrize(
    "name, backend", [("complex_4", "table"), ("complex_4", "rules"), ("fleet_3", "rules")]
)
def test_snapshot_restores_an_episode_in_progress(name, backend):
    first = warehouse.parallel_env(map=name, backend=backend, max_steps=40)
    second = warehouse.parallel_env(map=name, backend=backend, max_steps=40)
    first.reset()
    rng = np.random.default_rng(3)
    for _ in range(17):
        first.step({a: int(rng.integers(4)) for a in first.agents})
    snap = first.snapshot()
    second.restore_on_next_reset(snap)
    second.reset()
    obs, infos = second.reset()  # still the snapshot: it holds until the next step
    assert second.agents == first.agents and second.snapshot() == snap
    assert all(infos[a]["steps"] == 17 for a in second.agents)
    for _ in range(40):
        if not first.agents:
            break
        actions = {a: int(rng.integers(4)) for a in first.agents}
        assert same(first.step(actions), second.step(actions))
    assert first.episode_returns == second.episode_returns
    fresh, _ = second.reset()
    assert second.snapshot()["steps"] == 0, "after a step, reset starts afresh"
