"""The env under outside libraries, with the settings docs/ECOSYSTEM.md gives: PettingZoo's own
tests (max_cycles, state), TorchRL's ``PettingZooWrapper`` (skipped without torchrl) and
Gymnasium's checker on a base install."""

from __future__ import annotations

import importlib.util
import re
import sys
import types
import warnings
from functools import partial

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from pettingzoo.test import max_cycles_test, state_test

import warehouse
from tests.helpers import ROOT
from warehouse import LEFT, RIGHT, UP

pytestmark = pytest.mark.filterwarnings("ignore:PettingZoo in TorchRL is tested:UserWarning")

# -- PettingZoo: max_cycles and the global state ----------------------------------------------


def test_pettingzoo_max_cycles_test_on_the_package():
    """PettingZoo's test calls ``mod.parallel_env(max_cycles=4)`` and ``mod.env(...)``."""
    max_cycles_test(warehouse)


def test_pettingzoo_max_cycles_test_on_a_fleet_that_stays():
    fleet = types.SimpleNamespace(
        parallel_env=partial(warehouse.parallel_env, map="fleet_3", finished="stay"),
        env=partial(warehouse.env, map="fleet_3", finished="stay"),
    )
    max_cycles_test(fleet)


def test_max_cycles_is_an_alias_of_max_steps():
    env = warehouse.parallel_env(max_cycles=7)
    assert env.max_steps == env.max_cycles == 7
    assert warehouse.parallel_env(max_steps=7, max_cycles=7).max_steps == 7
    assert warehouse.parallel_env().max_cycles == 500
    env.max_cycles = 9  # what PettingZoo's parallel_api_test does
    assert env.max_steps == 9
    with pytest.raises(ValueError, match="max_steps=5 and max_cycles=7 disagree"):
        warehouse.parallel_env(max_steps=5, max_cycles=7)
    with pytest.raises(ValueError, match="max_cycles must be a positive integer"):
        warehouse.parallel_env(max_cycles=0)


@pytest.mark.parametrize("state_mode", ["world", "observations"])
@pytest.mark.parametrize("name, n_robots", [("simple_3", 1), ("fleet_3", 3)])
def test_state_space_holds_every_state_of_a_random_rollout(name, n_robots, state_mode):
    env = warehouse.parallel_env(map=name, max_steps=150, state=state_mode)
    space = env.state_space
    size = env.observation_space("robot_0").shape[0]
    layout = warehouse.load_map(name)
    assert isinstance(space, gymnasium.spaces.Box) and space.dtype == np.float32
    if state_mode == "world":  # docs/RULES.md section 6.5: (3 + n) H W + P n
        cells = layout.height * layout.width
        assert space.shape == ((3 + n_robots) * cells + layout.n_pieces * n_robots,)
    else:
        assert space.shape == (n_robots * size,)
    assert (space.low.min(), space.low.max(), space.high.min(), space.high.max()) == (0, 0, 1, 1)
    rng = np.random.default_rng(0)
    env.reset(seed=0)
    states = [env.state()]
    for _ in range(400):
        if not env.agents:
            env.reset()
        env.step({a: int(rng.integers(4)) for a in env.agents})
        states.append(env.state())
    for state in states:
        assert state.dtype == np.float32 and space.contains(state)
    aec, parallel = (
        make(map=name, state=state_mode) for make in (warehouse.env, warehouse.parallel_env)
    )
    state_test(aec, parallel)


# -- TorchRL's PettingZooWrapper --------------------------------------------------------------

#: Rollouts per check. TorchRL's wrapper costs about 2.5 ms a step (the env 0.25 ms), so 20
#: random rollouts of 600 steps take 30 to 60 s; they were run by hand (no early end, no
#: error). The suite keeps one, with a robot that finishes early, to stay under 30 s.
ROLLOUTS = 1


@pytest.fixture(scope="module")
def torchrl():
    pytest.importorskip("torchrl")
    import torch
    from torchrl.envs.libs.pettingzoo import PettingZooWrapper

    return types.SimpleNamespace(torch=torch, Wrapper=PettingZooWrapper)


def random_but_robot_2_goes_down(torch, seed: int):
    """A policy for the group "robot" of fleet_3: random, except that robot_2 always moves
    down, which takes it from (3, 4) to the goal (6, 4) in 3 steps."""
    generator = torch.Generator().manual_seed(seed)

    def policy(td):
        actions = torch.randint(0, 4, (3,), generator=generator)
        actions[2] = warehouse.DOWN
        return td.set(("robot", "action"), actions)

    return policy


@pytest.mark.slow
def test_torchrl_default_wrapper_runs_a_fleet_that_stays(torchrl):
    """Default arguments (no mask, done on any robot): every episode ends only when every
    robot is done or at the step limit, although robot_2 finishes at step 3."""
    env = torchrl.Wrapper(warehouse.parallel_env(map="fleet_3", finished="stay"))
    assert env.use_mask is False and env.done_on_any is True
    resets = 0
    for seed in range(ROLLOUTS):
        td = env.rollout(
            600,
            policy=random_but_robot_2_goes_down(torchrl.torch, seed),
            break_when_any_done=False,
        )
        assert td.batch_size == (600,)
        done = td["next", "done"].squeeze(-1)
        robots = td["next", "robot"]
        all_done = robots["done"].squeeze(-1).all(-1)
        steps = robots["info", "steps"][:, 0]
        at_limit = steps == 500
        assert bool((done == all_done).all()), "the episode ends exactly when every robot is"
        assert bool((~done | robots["terminated"].squeeze(-1).all(-1) | at_limit).all())
        rewards = robots["reward"].squeeze(-1)
        start = 0
        for end in [*done.nonzero().squeeze(-1).tolist(), None]:
            episode = rewards[start:end]
            if len(episode) > 3:  # robot_2 waits with reward 0 while the others go on
                assert episode[3:, 2].abs().sum() == 0 and episode[3:, :2].abs().sum() > 0
            start = None if end is None else end + 1
        resets += int(done.sum())
    assert resets >= ROLLOUTS, "episodes ended and were reset inside the rollouts"


def test_torchrl_default_wrapper_ends_a_leaving_fleet_at_the_first_robot(torchrl):
    """Why fleets need ``finished="stay"`` or ``use_mask=True, done_on_any=False``: the
    default ends (and resets) the episode when robot_2 reaches the goal."""
    policy = random_but_robot_2_goes_down(torchrl.torch, 0)
    env = torchrl.Wrapper(warehouse.parallel_env(map="fleet_3"))
    with pytest.warns(UserWarning, match="2 of 3 robots are still on the grid") as caught:
        td = env.rollout(12, policy=policy, break_when_any_done=False)
    assert td["next", "done"].squeeze(-1).nonzero().squeeze(-1).tolist() == [2, 5, 8, 11]
    assert sum("still on the grid" in str(w.message) for w in caught) == 1, "warned once"
    # a trainer that leaves the episode on purpose says so, and is not warned
    for deliberate in (False, True):
        world = warehouse.parallel_env(map="fleet_3")
        world.reset(seed=0)
        moves = {"robot_0": warehouse.UP, "robot_1": warehouse.UP, "robot_2": warehouse.DOWN}
        for _ in range(3):  # robot_2 reaches the goal and leaves at step 3
            world.step({a: moves[a] for a in world.agents})
        assert world.agents == ["robot_0", "robot_1"]
        if deliberate:
            world.restore_on_next_reset(None)
        with warnings.catch_warnings(record=True) as seen:
            warnings.simplefilter("always", UserWarning)
            world.reset()
        assert any("still on the grid" in str(w.message) for w in seen) != deliberate
    env = torchrl.Wrapper(warehouse.parallel_env(map="fleet_3"), use_mask=True, done_on_any=False)
    with warnings.catch_warnings():
        warnings.simplefilter("error", UserWarning)  # the right settings: no warning
        warnings.filterwarnings("ignore", message=".*tested using version")
        td = env.rollout(12, policy=policy, break_when_any_done=False)
    assert not td["next", "done"].any()
    assert td["next", "robot", "mask"][2:].tolist() == [[True, True, False]] * 10


@pytest.mark.parametrize("state_mode, size", [("world", 6 * 63 + 4 * 3), ("observations", 3 * 42)])
def test_torchrl_reads_the_state_space(torchrl, state_mode, size):
    """fleet_3 (7x9, 3 robots, 4 pieces): the world's state is (3 + 3) x 63 + 4 x 3 long,
    v1's three observations of 42."""
    env = torchrl.Wrapper(
        warehouse.parallel_env(map="fleet_3", finished="stay", state=state_mode), return_state=True
    )
    spec = env.observation_spec["state"]
    assert spec.shape == (size,) and spec.dtype == torchrl.torch.float32
    assert float(spec.space.low.min()) == 0.0 and float(spec.space.high.max()) == 1.0
    td = env.rollout(5)
    assert td["state"].shape == (5, size) and spec.is_in(td["state"][0])


@pytest.mark.slow
def test_torchrl_aec_wrapper_runs_a_fleet_that_stays(torchrl):
    """TorchRL refuses an AEC env without ``use_mask=True``; with it, "stay" runs through
    several episodes, where "leave" fails PettingZoo's ``assert action is None``."""
    with pytest.raises(ValueError, match="use_mask=True"):
        torchrl.Wrapper(warehouse.env(map="fleet_3", finished="stay"))
    torch = torchrl.torch
    generator = torch.Generator().manual_seed(0)

    def policy(td):
        for robot in ("robot_0", "robot_1", "robot_2"):
            td.set((robot, "action"), torch.randint(0, 4, (1,), generator=generator))
        return td.set(("robot_2", "action"), torch.tensor([warehouse.DOWN]))

    env = torchrl.Wrapper(
        warehouse.env(map="fleet_3", finished="stay", max_steps=40), use_mask=True
    )
    for _ in range(ROLLOUTS):
        td = env.rollout(300, policy=policy, break_when_any_done=False)  # 100 cycles each
        ends = td["next", "done"].squeeze(-1).nonzero().squeeze(-1).tolist()
        assert len(ends) >= 2 and all(b - a == 120 for a, b in zip(ends, ends[1:]))
    leaving = torchrl.Wrapper(warehouse.env(map="fleet_3", max_steps=40), use_mask=True)
    with pytest.raises(AssertionError):
        leaving.rollout(30, policy=policy, break_when_any_done=False)


# -- Gymnasium ---------------------------------------------------------------------------------


def test_check_env_passes_without_matplotlib(monkeypatch, capsys):
    """``human`` is advertised; without matplotlib it prints the ansi text to stdout."""
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    monkeypatch.setitem(sys.modules, "matplotlib.pyplot", None)
    env = gymnasium.make(warehouse.ENV_ID)
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*different from the unwrapped version")
        check_env(env)
    assert "human" in env.metadata["render_modes"]
    assert "0..#P\n.#...\n" in capsys.readouterr().out, "human mode printed the grid"


def test_the_gymnasium_spec_has_the_step_limit():
    assert gymnasium.spec(warehouse.ENV_ID).max_episode_steps == 500
    assert gymnasium.make(warehouse.ENV_ID).spec.max_episode_steps == 500


@pytest.mark.parametrize("limit", [700, 30])
def test_make_with_max_episode_steps_moves_the_worlds_limit_too(limit):
    """``gymnasium.make(ID, max_episode_steps=N)``: the world truncates at step N with the
    TimeLimit, above and below its default of 500; an explicit ``max_steps`` is kept."""
    env = gymnasium.make(warehouse.ENV_ID, map="simple_3", max_episode_steps=limit)
    env.reset(seed=0)
    steps = 0
    while True:
        steps += 1
        _, _, terminated, truncated, info = env.step(UP)  # row 0: never the goal
        if terminated or truncated:
            break
    assert (steps, truncated, info["steps"]) == (limit, True, limit)
    assert env.unwrapped._env.max_steps == limit, "the world truncates there itself"
    kept = gymnasium.make(warehouse.ENV_ID, max_steps=20, max_episode_steps=limit)
    assert kept.unwrapped._env.max_steps == 20
    assert gymnasium.make(warehouse.ENV_ID).unwrapped._env.max_steps == 500


def test_a_random_episode_truncates_once_at_exactly_500_steps():
    """The world and Gymnasium's TimeLimit truncate on the same step. The random policy
    keeps to row 0 of simple_3 (up, left, right), so it never reaches the goal."""
    env = gymnasium.make(warehouse.ENV_ID, map="simple_3")
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    flags = []
    while not flags or not any(flags[-1]):
        _, _, terminated, truncated, info = env.step(int(rng.choice([UP, LEFT, RIGHT])))
        flags.append((terminated, truncated))
    assert len(flags) == 500 and flags[-1] == (False, True) and info["steps"] == 500
    with pytest.raises(RuntimeError, match="episode is over"):
        env.unwrapped.step(UP)
    env = gymnasium.make(warehouse.ENV_ID, map="simple_3", max_steps=40)
    env.reset(seed=0)
    steps = 1
    while not env.step(UP)[3]:
        steps += 1
    assert steps == 40, "a lower max_steps is the world's own limit"


# -- docs/ECOSYSTEM.md -------------------------------------------------------------------------


def test_the_version_is_stated_in_one_place_per_api_and_documented():
    """The PettingZoo name and the Gymnasium id carry the same version, and both the env's
    docstring and docs/ECOSYSTEM.md have the version history."""
    name = warehouse.WarehouseEnv.metadata["name"]
    assert name == "warehouse_v2" and warehouse.ENV_ID.endswith("-v" + name.rsplit("_v")[1])
    text = (ROOT / "docs" / "ECOSYSTEM.md").read_text()
    for doc in (text, warehouse.WarehouseEnv.__doc__):
        assert "Version history" in doc or "Version History" in doc
        assert name in doc and warehouse.ENV_ID in doc
        assert "bump" in doc


@pytest.mark.slow
def test_the_snippets_of_ecosystem_md_run(torchrl):
    """Each ``python`` block of docs/ECOSYSTEM.md, in order in one namespace; the SuperSuit
    block only when SuperSuit is installed; the RLlib block runs with the ``rllib`` extra
    (which ``[dev]`` leaves out: it pins gymnasium) and, without it, stops at RLlib's
    imports."""
    text = (ROOT / "docs" / "ECOSYSTEM.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, re.S)
    assert len(blocks) == 8
    namespace: dict = {}
    for block in blocks:
        if "import supersuit" in block and importlib.util.find_spec("supersuit") is None:
            continue
        if "ray.rllib" in block and not _rllib_installed():
            # without the extra the block fails as the doc says it does: RLlib's imports
            with pytest.raises(ImportError):
                exec(compile(block, "docs/ECOSYSTEM.md", "exec"), dict(namespace))
            continue
        exec(compile(block, "docs/ECOSYSTEM.md", "exec"), namespace)
    assert namespace["td"].batch_size == (60,), "the AEC rollout ran"
    assert namespace["observation"].shape == (3 * 9 + 4 + 2,)
    assert namespace["rollout"].batch_size == (8, 50), "the vector env's rollout ran"
    assert namespace["ranged"]["robot", "mask"].shape == (60, 4), "the robot range's rollout ran"


def _rllib_installed() -> bool:
    """RLlib's own dependencies (the ``rllib`` extra), not only ``ray``."""
    return all(importlib.util.find_spec(name) for name in ("tree", "pandas", "pyarrow"))


def test_supersuit_vector_env_needs_robots_that_stay():
    supersuit = pytest.importorskip("supersuit")
    vec = supersuit.pettingzoo_env_to_vec_env_v1(
        warehouse.parallel_env(map="fleet_3", finished="stay", max_steps=20)
    )
    observations, _ = vec.reset(seed=0)
    assert observations.shape == (3, 42)
    down = np.full(3, warehouse.DOWN)  # robot_2 finishes at step 3, the others bump
    for step in range(1, 41):
        observations, rewards, terminated, truncated, _ = vec.step(down)
        assert observations.shape == (3, 42)
        if step in (3, 23):
            assert rewards[2] == 99.0
        assert bool(terminated.any() or truncated.any()) == (step % 20 == 0), step
    leaving = supersuit.pettingzoo_env_to_vec_env_v1(warehouse.parallel_env(map="fleet_3"))
    leaving.reset(seed=0)
    with pytest.raises(AssertionError, match="varying numbers of active agents"):
        for _ in range(4):
            leaving.step(down)
    # black_death_v3 (3.11) keeps its agents after the world's episode ended, so the next
    # step stops with the env's own error (docs/ECOSYSTEM.md states this symptom).
    dead = supersuit.black_death_v3(warehouse.parallel_env(map="fleet_3", finished="stay"))
    dead.reset(seed=0)
    dead.unwrapped.max_steps = 2
    dead.step({a: warehouse.UP for a in dead.agents})
    dead.step({a: warehouse.UP for a in dead.agents})
    assert dead.agents and not dead.unwrapped.agents
    with pytest.raises(RuntimeError, match="the episode is over; call reset"):
        dead.step({a: warehouse.UP for a in dead.agents})


def test_every_bundled_map_has_its_own_gymnasium_id_and_the_module_form_works():
    """``warehouse/<map>-v2`` per bundled map (one robot), and CleanRL's ``--env-id`` form
    ``warehouse:ID`` in a fresh process that never imported warehouse."""
    import subprocess
    import sys

    for name in warehouse.bundled_maps():
        env = gymnasium.make(f"warehouse/{name}-v2")
        assert env.unwrapped.layout.name == name and env.unwrapped.layout.n_robots == 1, name
        for old in (0, 1):
            assert gymnasium.spec(f"warehouse/{name}-v{old}").kwargs == {"map": name}
    code = (
        "import gymnasium; env = gymnasium.make('warehouse:warehouse/complex_4-v2'); "
        "obs, _ = env.reset(seed=0); print(env.unwrapped.layout.name, obs.shape)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split()[0] == "complex_4"
