"""``finished="stay"``: robots that finished wait off the grid, in ``agents``, until the episode
ends; ``"leave"`` (the default) drops them at once. The rules are the same in both."""

from __future__ import annotations

import numpy as np
import pytest
from pettingzoo.test import api_test, parallel_api_test
from pettingzoo.utils.conversions import parallel_to_aec

import warehouse
from tests.helpers import same
from warehouse import DOWN, RIGHT, UP

#: Two robots; robot_0 reaches the goal after two RIGHTs, robot_1 after RIGHT, RIGHT, UP, which
#: enters the cell robot_0 finished on.
TWO_ROBOTS = warehouse.parse_map("S.G\nS..\n")
PLAN = [(RIGHT, RIGHT), (RIGHT, RIGHT), (UP, UP)]


def test_stay_passes_the_pettingzoo_api_tests_on_a_fleet():
    parallel_api_test(warehouse.parallel_env(map="fleet_3", finished="stay"), num_cycles=1000)
    api_test(parallel_to_aec(warehouse.parallel_env(map="fleet_3", finished="stay")))
    api_test(warehouse.env(map="fleet_3", finished="stay"))


def test_a_robot_that_finished_first_stays_with_reward_0_while_the_other_continues():
    env = warehouse.parallel_env(map=TWO_ROBOTS, finished="stay")
    env.reset()
    everyone = ["robot_0", "robot_1"]
    obs, rewards, terms, truncs, _ = env.step({"robot_0": RIGHT, "robot_1": RIGHT})
    obs, rewards, terms, truncs, _ = env.step({"robot_0": RIGHT, "robot_1": RIGHT})
    assert rewards == {"robot_0": -1.0, "robot_1": -1.0}  # robot_0 entered the goal
    assert env.agents == everyone, "robot_0 stays in agents"
    assert terms == truncs == {"robot_0": False, "robot_1": False}, "flags wait for the end"
    at_goal = obs["robot_0"].copy()
    assert at_goal[-2:].tolist() == [0.0, 1.0], "its observation is taken at the goal (0, 2)"
    robots_layer = obs["robot_1"][27:36].reshape(3, 3)
    assert robots_layer[0, 1] == 0.0, "robot_1 does not see robot_0, which left the grid"
    # robot_0's actions are accepted and ignored (even a bad one); robot_1 enters the goal,
    # the cell robot_0 finished on: nobody blocks it.
    obs, rewards, terms, truncs, _ = env.step({"robot_0": 99, "robot_1": UP})
    assert rewards == {"robot_0": 0.0, "robot_1": -1.0}
    assert same(obs["robot_0"], at_goal), "the waiting robot keeps its last observation"
    assert terms == {"robot_0": True, "robot_1": True} and truncs == {a: False for a in everyone}
    assert env.agents == [], "the episode ended for everyone at once"
    assert env.episode_returns == {"robot_0": -2.0, "robot_1": -3.0}


def test_a_waiting_robot_needs_no_action_and_its_observation_is_a_copy():
    env = warehouse.parallel_env(map=TWO_ROBOTS, finished="stay")
    env.reset()
    for step in PLAN[:2]:
        obs, *_ = env.step(dict(zip(env.agents, step)))
    obs, *_ = env.step({"robot_1": DOWN})  # robot_1 bumps the border; robot_0 waits
    obs["robot_0"][:] = 7.0  # the caller may scribble on what it got
    again, rewards, terms, _, _ = env.step({"robot_1": DOWN})
    assert again["robot_0"].max() <= 1.0 and rewards["robot_0"] == 0.0
    assert not any(terms.values())


def test_at_the_step_limit_finished_robots_are_terminated_the_others_truncated():
    env = warehouse.parallel_env(map=TWO_ROBOTS, finished="stay", max_steps=4)
    env.reset()
    for step in PLAN[:2]:
        _, _, terms, truncs, _ = env.step(dict(zip(env.agents, step)))
    _, _, terms, truncs, _ = env.step({"robot_0": RIGHT, "robot_1": DOWN})
    assert not any(terms.values()) and not any(truncs.values())
    _, rewards, terms, truncs, _ = env.step({"robot_0": RIGHT, "robot_1": DOWN})
    assert terms == {"robot_0": True, "robot_1": False}
    assert truncs == {"robot_0": False, "robot_1": True}
    assert rewards == {"robot_0": 0.0, "robot_1": -11.0} and env.agents == []


def test_leave_is_the_default_and_drops_a_finished_robot_at_once():
    env = warehouse.parallel_env(map=TWO_ROBOTS)
    assert env.finished == "leave"
    env.reset()
    env.step({"robot_0": RIGHT, "robot_1": RIGHT})
    _, _, terms, _, _ = env.step({"robot_0": RIGHT, "robot_1": RIGHT})
    assert terms == {"robot_0": True, "robot_1": False} and env.agents == ["robot_1"]


@pytest.mark.parametrize("seed", [0, 1])
def test_stay_and_leave_play_the_same_world(seed):
    """Only what the adapter reports differs: the rules' state, the live robots' rewards and
    the episode returns are the same step by step."""
    leave = warehouse.parallel_env(map="fleet_3", max_steps=120)
    stay = warehouse.parallel_env(map="fleet_3", max_steps=120, finished="stay")
    leave.reset(), stay.reset()
    rng = np.random.default_rng(seed)
    finished_early = False
    while leave.agents:
        actions = {a: int(rng.integers(4)) for a in stay.agents}
        if actions.get("robot_2") is not None and leave.state_arrays.steps[0] < 3:
            actions["robot_2"] = DOWN  # robot_2 reaches the goal at step 3
        before = list(leave.agents)
        _, r_leave, _, _, _ = leave.step({a: actions[a] for a in before})
        _, r_stay, _, _, _ = stay.step(actions)
        s1, s2 = leave.state_arrays, stay.state_arrays
        assert all(np.array_equal(getattr(s1, k), getattr(s2, k)) for k in vars(s1))
        assert all(r_stay[a] == r_leave[a] for a in before)
        assert all(r_stay[a] == 0.0 for a in stay.possible_agents if a not in before)
        finished_early |= 0 < len(leave.agents) < 3
    assert stay.agents == [] and leave.episode_returns == stay.episode_returns
    assert finished_early, "a robot finished while others went on"


def test_snapshot_keeps_a_waiting_robot_waiting():
    first = warehouse.parallel_env(map=TWO_ROBOTS, finished="stay")
    second = warehouse.parallel_env(map=TWO_ROBOTS, finished="stay")
    first.reset()
    for step in PLAN[:2]:
        first.step(dict(zip(first.agents, step)))
    snap = first.snapshot()
    obs, _ = second.reset(options={"snapshot": snap})
    assert second.agents == first.agents == ["robot_0", "robot_1"]
    assert obs["robot_0"][-2:].tolist() == [0.0, 1.0], "the waiting robot's view at the goal"
    assert same(second.step({"robot_1": UP}), first.step({"robot_1": UP}))


def test_bad_finished_value():
    with pytest.raises(ValueError, match="finished must be 'leave' or 'stay'"):
        warehouse.parallel_env(finished="wait")
