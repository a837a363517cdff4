"""One source of truth, two speeds: tables, batched rules and the env give identical worlds."""

from __future__ import annotations

import numpy as np
import pytest

import warehouse
from tests.helpers import ALL_MAPS, same
from warehouse import ObservationConfig, Rewards, compile_observations, compile_transitions, rules

SINGLE = [m for m in ALL_MAPS if warehouse.load_map(m).n_robots == 1]


@pytest.mark.parametrize("name", SINGLE)
@pytest.mark.slow
def test_table_and_rules_backends_give_identical_episodes(name):
    logs = []
    for backend in ("table", "rules"):
        env = warehouse.parallel_env(map=name, backend=backend, max_steps=80)
        rng = np.random.default_rng(5)
        log = [env.reset(seed=5)]
        for _ in range(1500):
            if not env.agents:
                log.append(env.reset())
                continue
            log.append(env.step({"robot_0": int(rng.integers(4))}))
        logs.append(log)
    assert same(logs[0], logs[1])


@pytest.mark.parametrize("name", SINGLE)
def test_batched_rules_match_separate_envs(name):
    """B worlds stepped as one batch == B PettingZoo envs stepped one by one."""
    layout = warehouse.load_map(name)
    batch, steps, max_steps = 16, 120, 50
    config = ObservationConfig(3)
    rng = np.random.default_rng(0)
    actions = rng.integers(0, 4, size=(steps, batch))
    envs = [warehouse.parallel_env(map=name, max_steps=max_steps) for _ in range(batch)]
    for env in envs:
        env.reset()
    state = rules.initial_state(layout, batch)
    for t in range(steps):
        live = state.active[:, 0].copy()
        state, out = rules.step(layout, state, actions[t][:, None], Rewards(), max_steps)
        obs = rules.observe(layout, state, config)
        for b, env in enumerate(envs):
            if not live[b]:
                assert not env.agents
                continue
            o, r, term, trunc, info = env.step({"robot_0": int(actions[t, b])})
            assert np.array_equal(o["robot_0"], obs[b, 0])
            assert r["robot_0"] == out.reward[b, 0]
            assert (term["robot_0"], trunc["robot_0"]) == (
                out.terminated[b, 0],
                out.truncated[b, 0],
            )
            assert info["robot_0"]["position"].tolist() == state.positions[b, 0].tolist()
            assert info["robot_0"]["carrying"] == state.carrying()[b, 0]


def test_table_gather_equals_rules_for_every_state_and_action():
    for name in SINGLE:
        layout = warehouse.load_map(name)
        table = compile_transitions(layout)
        obs_table = compile_observations(layout, ObservationConfig(3))
        states = table.states()
        for action in range(4):
            nxt, out = rules.step(layout, states, np.full((table.n_states, 1), action))
            index = table.next_state[:, action]
            assert np.array_equal(table.position[index], nxt.positions[:, 0])
            assert np.array_equal(table.reward[:, action], out.reward[:, 0])
            assert np.array_equal(table.terminated[:, action], out.terminated[:, 0])
            back = table.states_at(index)
            assert np.array_equal((back.owner != -1), (nxt.owner != -1))
            assert np.array_equal(
                obs_table[index], rules.observe(layout, nxt, ObservationConfig(3))[:, 0]
            )


def test_fleet_env_matches_batched_rules():
    layout = warehouse.load_map("fleet_3")
    batch, max_steps = 8, 40
    rng = np.random.default_rng(1)
    envs = [warehouse.parallel_env(map="fleet_3", max_steps=max_steps) for _ in range(batch)]
    for env in envs:
        env.reset()
    state = rules.initial_state(layout, batch)
    config = ObservationConfig(3)
    for _ in range(max_steps):
        actions = rng.integers(0, 4, size=(batch, 3))
        live = state.active.copy()
        state, out = rules.step(layout, state, actions, Rewards(), max_steps)
        obs = rules.observe(layout, state, config)
        for b, env in enumerate(envs):
            names = list(env.agents)
            o, r, term, trunc, _ = env.step({a: int(actions[b, int(a[-1])]) for a in names})
            for a in names:
                i = int(a[-1])
                assert live[b, i]
                assert np.array_equal(o[a], obs[b, i]) and r[a] == out.reward[b, i]
                assert term[a] == out.terminated[b, i] and trunc[a] == out.truncated[b, i]
