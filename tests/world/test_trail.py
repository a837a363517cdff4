"""The trail layer of the agnostic observation (docs/RULES.md section 10.6): the cells a robot
left in its last K steps, the latest brightest, checked against the positions the env
reports, through every adapter and across snapshots."""

from __future__ import annotations

import numpy as np
import pytest

import warehouse
from warehouse.types import ObservationConfig

SPEC = "generated:4-6x4-6:p1-3:w0.2"
MAX = (6, 6, 3)


def _expected_trail(history: list[tuple[int, int]], here: tuple[int, int], k: int) -> np.ndarray:
    """The trail layer written out: ``history`` the robot's cells before each step so far
    (oldest first); the cell j + 1 steps back gets (k - j) / k, the brightest where several
    fall on one cell."""
    rows, cols = 2 * MAX[0] - 1, 2 * MAX[1] - 1
    layer = np.zeros((rows, cols), dtype=np.float32)
    for j, (r, c) in enumerate(reversed(history[-k:])):
        spot = (r - here[0] + MAX[0] - 1, c - here[1] + MAX[1] - 1)
        layer[spot] = max(layer[spot], (k - j) / k)
    return layer


@pytest.mark.parametrize("k", [1, 3, 8])
def test_the_layer_shows_the_cells_left_in_the_last_k_steps(k):
    env = warehouse.parallel_env(layouts=SPEC, observation="agnostic", observation_max=MAX,
                                 trail=k, max_steps=40)  # fmt: skip
    rows, cols = 2 * MAX[0] - 1, 2 * MAX[1] - 1
    view = rows * cols
    assert env.observation_space("robot_0").shape == (4 * view + 1,)
    rng = np.random.default_rng(k)
    checked = 0
    for episode in range(6):
        obs, info = env.reset(seed=episode)
        history: list[tuple[int, int]] = []
        here = tuple(int(x) for x in info["robot_0"]["position"])
        while True:
            layer = obs["robot_0"][3 * view : 4 * view].reshape(rows, cols)
            assert np.array_equal(layer, _expected_trail(history, here, k)), (episode, history)
            checked += 1
            history.append(here)
            obs, _, term, trunc, info = env.step({"robot_0": int(rng.integers(4))})
            if term["robot_0"] or trunc["robot_0"]:
                break
            here = tuple(int(x) for x in info["robot_0"]["position"])
    assert checked > 60
    # the layers before it are the agnostic view without a trail, unchanged
    plain = warehouse.parallel_env(layouts=SPEC, observation="agnostic", observation_max=MAX)
    a, _ = plain.reset(seed=3)
    b, _ = env.reset(seed=3)
    assert np.array_equal(a["robot_0"][: 3 * view], b["robot_0"][: 3 * view])
    assert a["robot_0"][-1] == b["robot_0"][-1]


def test_a_fleet_robot_sees_its_own_trail_and_the_others_as_before():
    where = dict(map="fleet_corridor", observation="agnostic", observation_max=(4, 13, 5))
    env = warehouse.parallel_env(**where, trail=2)
    plain = warehouse.parallel_env(**where)
    obs, _ = env.reset(seed=0)
    ref, _ = plain.reset(seed=0)
    rows, cols = 7, 25
    view = rows * cols
    for t in range(6):
        for agent in env.agents:
            assert np.array_equal(obs[agent][: 4 * view], ref[agent][: 4 * view])
        actions = {a: (t + i) % 4 for i, a in enumerate(env.agents)}
        positions = {a: tuple(env.state_arrays.positions[0, i]) for i, a in enumerate(env.agents)}
        obs, *_ = env.step(actions)
        ref, *_ = plain.step(actions)
        for i, agent in enumerate(env.agents):
            here = tuple(env.state_arrays.positions[0, i])
            layer = obs[agent][4 * view : 5 * view].reshape(rows, cols)
            r, c = (positions[agent][0] - here[0] + 3, positions[agent][1] - here[1] + 12)
            assert layer[r, c] == 1.0 and layer.sum() >= 1.0


def test_a_snapshot_carries_the_trail():
    env = warehouse.parallel_env(layouts=SPEC, observation="agnostic", observation_max=MAX,
                                 trail=4, max_steps=60)  # fmt: skip
    for seed in range(50):  # a level whose episode outlasts the seven steps below
        env.reset(seed=seed)
        for action in (3, 1, 1, 2, 0, 3, 3):
            if env.agents:
                env.step({"robot_0": action})
        if env.agents:
            break
    env.reset(seed=seed)
    for action in (3, 1, 1, 2):
        env.step({"robot_0": action})
    snapshot = env.snapshot()
    assert len(snapshot["trail"][0]) == 4
    later = [env.step({"robot_0": a})[0]["robot_0"] for a in (0, 3, 3)]
    other = warehouse.parallel_env(layouts=SPEC, observation="agnostic", observation_max=MAX,
                                   trail=4, max_steps=60)  # fmt: skip
    other.reset(options={"snapshot": snapshot})
    again = [other.step({"robot_0": a})[0]["robot_0"] for a in (0, 3, 3)]
    assert all(np.array_equal(x, y) for x, y in zip(later, again))


def test_the_vector_env_resets_a_worlds_trail_with_its_episode():
    vec = warehouse.vector_env(4, layouts=SPEC, observation="agnostic", observation_max=MAX,
                               trail=3, max_steps=20)  # fmt: skip
    vec.reset(seed=0)
    for _ in range(3):
        vec.step(np.array([0, 1, 2, 3]))
    assert (vec._stepper.state.trail >= 0).all()
    vec.reset(options={"reset_mask": np.array([False, True, False, False])})
    trail = vec._stepper.state.trail
    assert (trail[1] == -1).all() and (trail[[0, 2, 3]] >= 0).all()


def test_bad_trails_get_one_line():
    with pytest.raises(ValueError, match="trail=2 is a layer of the agnostic view"):
        warehouse.parallel_env(map="simple_3", trail=2)
    for bad in (-1, True, 1.5):
        with pytest.raises(ValueError, match="trail must be an integer >= 0"):
            ObservationConfig(kind="agnostic", trail=bad)
    with pytest.raises(ValueError, match="backend 'table' does not serve a trail layer"):
        warehouse.parallel_env(map="simple_3", observation="agnostic", trail=2, backend="table")
    # auto: the rules serve it
    env = warehouse.parallel_env(map="simple_3", observation="agnostic", trail=2)
    assert env.reset(seed=0)[0]["robot_0"].shape == (4 * 19 * 19 + 1,)


def test_an_env_with_a_trail_passes_pettingzoos_and_gymnasiums_checks():
    from gymnasium.utils.env_checker import check_env
    from pettingzoo.test import parallel_api_test

    kwargs = dict(layouts=SPEC, observation="agnostic", observation_max=MAX, trail=4)
    parallel_api_test(warehouse.parallel_env(**kwargs), num_cycles=200)
    check_env(warehouse.PieceCollectEnv(**kwargs), skip_render_check=True)
